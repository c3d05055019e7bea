"""Evaluate every kept policy checkpoint of a run on the same seeds, to choose one.

Selection seeds must differ from the reported ones (PushT reports 100000..): the default
200000.. keeps the choice honest.

    python benchmarks/checkpoint_sweep.py runs/pusht --env pusht --episodes 200 --seed 200000
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from vqbet_cli.artifacts.loader import default_sampling, load_policy
from vqbet_cli.evaluate.rollouts import run_episodes, summarise


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--env", default=None)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=200000)
    parser.add_argument("--metric", default="final_coverage")
    args = parser.parse_args()
    steps = sorted(
        int(p.name.split("_")[1]) for p in (args.run / "policy" / "checkpoints").glob("step_*")
    )
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows = []
    for step in steps:
        start = time.perf_counter()
        policy = load_policy(args.run, sampling=default_sampling(args.run), checkpoint=step)
        env = args.env or policy.env
        metrics = summarise(env, seeds, run_episodes(policy, env, seeds))
        value = metrics[args.metric]
        row = {
            "step": step,
            args.metric: value["mean"] if isinstance(value, dict) else value,
            "ci95": [value["ci95_low"], value["ci95_high"]] if isinstance(value, dict) else None,
            "success_rate": metrics["success_rate"]["mean"],
            "seconds": round(time.perf_counter() - start, 1),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    best = max(rows, key=lambda r: r[args.metric])
    print(json.dumps({"best_step": best["step"], args.metric: best[args.metric]}))


if __name__ == "__main__":
    main()
