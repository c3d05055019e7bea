"""Batched against sequential closed-loop evaluation, measured in one run.

Runs the same episodes (same environment seeds, same sampling seed) three ways: one
episode at a time, all of them side by side in this process, and side by side with the
environments stepped in worker processes. For each it prints the wall time, the time spent
in the policy and in the environments' physics, and checks that the metrics agree exactly.
The order of the three modes rotates over `--repeats` rounds and medians are reported, so
a load spike on a shared machine does not favour one mode.

Usage: python benchmarks/performance/batched_eval.py --policy zoo:pusht --episodes 50 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.evaluate.rollouts import Timing, run_episodes, summarise


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="zoo:pusht")
    parser.add_argument("--env", default=None)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    policy = load_policy(args.policy)
    env = args.env or policy.env
    seeds = list(range(args.seed, args.seed + args.episodes))
    modes = {
        "sequential": {"batch_size": 1, "workers": 1},
        "batched": {"batch_size": args.episodes, "workers": 1},
        f"batched+{args.workers}workers": {"batch_size": args.episodes, "workers": args.workers},
    }
    times: dict[str, list[tuple[float, float, float]]] = {name: [] for name in modes}
    metrics: dict[str, dict] = {}
    names = list(modes)
    for repeat in range(args.repeats):
        for name in names[repeat % len(names) :] + names[: repeat % len(names)]:
            timing = Timing()
            start = time.perf_counter()
            episodes = run_episodes(policy, env, seeds, timing=timing, **modes[name])
            wall = time.perf_counter() - start
            times[name].append((wall, timing.policy_s, timing.env_s))
            result = summarise(env, seeds, episodes)
            result["per_episode"] = [e.summary() for e in episodes]
            if name in metrics and metrics[name] != result:
                raise SystemExit(f"{name}: results changed between repeats")
            metrics[name] = result
    reference = metrics["sequential"]
    sequential_wall = statistics.median(t[0] for t in times["sequential"])
    for name, rows in times.items():
        wall = statistics.median(t[0] for t in rows)
        policy_s = statistics.median(t[1] for t in rows)
        env_s = statistics.median(t[2] for t in rows)
        print(
            json.dumps(
                {
                    "mode": name,
                    "wall_s": round(wall, 2),
                    "policy_s": round(policy_s, 2),
                    "env_s": round(env_s, 2),
                    "speedup_vs_sequential": round(sequential_wall / wall, 2),
                    "identical_to_sequential": metrics[name] == reference,
                    "walls": [round(t[0], 2) for t in rows],
                }
            )
        )
    headline = {k: v for k, v in reference.items() if isinstance(v, dict) and "mean" in v}
    print(json.dumps({"env": env, "episodes": args.episodes, "metrics": headline}))


if __name__ == "__main__":
    main()
