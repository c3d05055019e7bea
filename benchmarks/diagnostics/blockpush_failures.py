"""How a BlockPush policy's failed rollouts fail: for each rollout that placed one block,
the closest the other block came to the free target, and which block was pushed first.

    python benchmarks/diagnostics/blockpush_failures.py [--policy zoo:blockpush] [--episodes 100]
        [--seed 100000]

Prints one JSON object: counts of rollouts by blocks placed, and per one-block failure the
closest approach (metres), how far the missed block travelled, and whether it was pushed
before the placed one.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from vqbet_cli import load_policy
from vqbet_cli.evaluate.rollouts import run_episodes

MOVED = 0.01  # a block counts as pushed once it is this far (metres) from its start


def _first_push(obs: np.ndarray, block: int) -> int:
    xy = obs[:, 3 * block : 3 * block + 2]
    moved = np.linalg.norm(xy - xy[0], axis=1) > MOVED
    return int(np.argmax(moved)) if moved.any() else len(obs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="zoo:blockpush")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=100000)
    args = parser.parse_args()
    seeds = list(range(args.seed, args.seed + args.episodes))
    episodes = run_episodes(load_policy(args.policy), "blockpush", seeds, record=True)
    placed = {0: 0, 1: 0, 2: 0}
    misses = []
    for episode in episodes:
        placements = episode.final_info["placements"]
        placed[len(placements)] += 1
        if len(placements) != 1:
            continue
        obs = np.asarray(episode.obs, dtype=np.float64)
        (block, target), other = placements[0], 1 - placements[0][0]
        free = 1 - target
        gap = np.hypot(
            obs[:, 3 * other] - obs[:, 6 + 3 * free], obs[:, 3 * other + 1] - obs[:, 7 + 3 * free]
        )
        travel = np.linalg.norm(
            obs[-1, 3 * other : 3 * other + 2] - obs[0, 3 * other : 3 * other + 2]
        )
        misses.append(
            {
                "seed": episode.seed,
                "closest_m": round(float(gap.min()), 4),
                "missed_block_travel_m": round(float(travel), 3),
                "missed_block_pushed_first": _first_push(obs, other) < _first_push(obs, block),
            }
        )
    closest = np.array([m["closest_m"] for m in misses])
    print(
        json.dumps(
            {
                "policy": args.policy,
                "episodes": len(episodes),
                "blocks_placed": placed,
                "one_block_failures": len(misses),
                "closest_min_max_m": [float(closest.min()), float(closest.max())]
                if len(misses)
                else None,
                "within_0.05_m": int((closest <= 0.05).sum()),
                "missed_block_pushed_first": sum(m["missed_block_pushed_first"] for m in misses),
                "failures": sorted(misses, key=lambda m: m["closest_m"]),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
