"""Success of the scripted BlockPush oracle over seeded episodes, and how its modes spread.

Episode i resets the environment with seed S+i and makes the expert with
`make_expert(env, np.random.default_rng(S+i), noise)`, as `vqbet data collect` does. An
episode counts as a success when both blocks were placed in the order the oracle chose
(info["mode"] == oracle.mode). Prints one JSON object.

    python benchmarks/experts/blockpush_oracle.py [--episodes 1000] [--seed 0] [--noise 0.0]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from vqbet_cli.envs.blockpush.env import N_MODES, BlockPushEnv, mode_name
from vqbet_cli.envs.blockpush.expert import make_expert


def run_episode(env: BlockPushEnv, seed: int, noise: float) -> dict[str, int | bool]:
    expert = make_expert(env, np.random.default_rng(seed), noise)
    obs, info = env.reset(seed=seed)
    expert.reset(obs)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        steps += 1
        if terminated or truncated:
            break
    return {
        "chosen": expert.mode,
        "env_mode": int(info["mode"]),
        "n_placed": int(info["n_placed"]),
        "success": bool(info["is_success"]) and int(info["mode"]) == expert.mode,
        "steps": steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise", type=float, default=0.0)
    parser.add_argument("--failures", action="store_true", help="list the failed seeds")
    options = parser.parse_args()
    env = BlockPushEnv()
    start = time.perf_counter()
    results = [run_episode(env, options.seed + i, options.noise) for i in range(options.episodes)]
    wall = time.perf_counter() - start
    n = len(results)
    chosen = [sum(r["chosen"] == m for r in results) for m in range(N_MODES)]
    succeeded = [sum(r["chosen"] == m and r["success"] for r in results) for m in range(N_MODES)]
    total_steps = sum(int(r["steps"]) for r in results)
    report = {
        "episodes": n,
        "seed": options.seed,
        "noise": options.noise,
        "success_rate": sum(bool(r["success"]) for r in results) / n,
        "both_placed_rate": sum(r["n_placed"] == 2 for r in results) / n,
        "wrong_mode_rate": sum(r["n_placed"] >= 1 and r["env_mode"] != r["chosen"] for r in results)
        / n,
        "mode_names": [mode_name(m) for m in range(N_MODES)],
        "mode_counts": chosen,
        "mode_fractions": [c / n for c in chosen],
        "mode_success_counts": succeeded,
        "mean_episode_length": total_steps / n,
        "mean_success_length": (
            float(np.mean([r["steps"] for r in results if r["success"]]))
            if any(r["success"] for r in results)
            else None
        ),
        "wall_seconds": wall,
        "ms_per_step": 1000 * wall / max(total_steps, 1),
    }
    if options.failures:
        report["failed_seeds"] = [
            options.seed + i for i, r in enumerate(results) if not r["success"]
        ]
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
