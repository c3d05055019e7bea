"""Open-loop plan scores on held-out driving scenes (src/vqbet_cli/envs/driving/plans.py):
L2 and collisions at 1, 2 and 3 s of each policy's plans and of the expert's own, on the
same logged samples, and whether the plans follow a swapped mission.

    python benchmarks/driving/plans.py --episodes 100 --seed 100000 \
        --policy vqbet=runs/driving --policy bc=runs/driving-bc --json out.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--policy", action="append", default=[], help="NAME=RUN|FOLDER|zoo:X")
    parser.add_argument("--sampling-seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    from vqbet_cli.artifacts.loader import load_policy
    from vqbet_cli.envs.driving.plans import mission_following, record_scenes, score_plans
    from vqbet_cli.models.policy import SamplingConfig

    started = time.time()
    scenes = record_scenes(range(args.seed, args.seed + args.episodes))
    print(
        f"logged {len(scenes)} samples of {args.episodes} scenes in {time.time() - started:.0f} s"
    )
    results = {"expert": score_plans(scenes.expert_plans, scenes)}
    for entry in args.policy:
        name, _, where = entry.partition("=")
        policy = load_policy(where, sampling=SamplingConfig(seed=args.sampling_seed))

        def plan(obs: np.ndarray, policy=policy) -> np.ndarray:
            policy.reset(batch_size=len(obs))
            return policy.act_batch(obs)

        results[name] = {**score_plans(plan(scenes.obs), scenes), **mission_following(plan, scenes)}
    for name, scores in results.items():
        cells = ", ".join(f"{k} {v:.3f}" for k, v in scores.items() if k != "samples")
        print(f"{name}: {cells}")
    if args.json:
        record = {
            "command": "python benchmarks/driving/plans.py "
            + " ".join(f"--policy {p}" for p in args.policy)
            + f" --episodes {args.episodes} --seed {args.seed}",
            "host": platform.processor() or platform.machine(),
            "date": time.strftime("%Y-%m-%d"),
            "results": results,
        }
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
