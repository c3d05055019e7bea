"""Success of an environment's scripted expert over seeded episodes, how its modes spread,
and the environment's step time, for any registered environment with an expert.

Episode i is `vqbet data collect`'s episode of seed S+i (collect.episodes.run_expert_episode:
the environment reset with that seed, the expert made from a generator of it). An episode
counts as a success when the environment reports success in the mode the expert chose
(for experts without modes, success alone). Prints one JSON object.

    python benchmarks/experts/expert_success.py --env ur3blockpush [--episodes 1000]
        [--seed 0] [--noise 0.0] [--failures]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

from vqbet_cli.collect.episodes import run_expert_episode
from vqbet_cli.stats import entropy_bits, proportion_interval


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise", type=float, default=0.0)
    parser.add_argument("--failures", action="store_true", help="list the failed seeds")
    options = parser.parse_args()
    start = time.perf_counter()
    episodes = [
        run_expert_episode(options.env, options.seed + i, options.noise)
        for i in range(options.episodes)
    ]
    wall = time.perf_counter() - start
    n = len(episodes)
    succeeded = [e.success and (e.mode < 0 or e.env_mode == e.mode) for e in episodes]
    chosen = Counter(e.mode for e in episodes)
    done_modes = Counter(e.env_mode for e, ok in zip(episodes, succeeded, strict=True) if ok)
    steps = sum(len(e.actions) for e in episodes)
    report = {
        "env": options.env,
        "episodes": n,
        "seed": options.seed,
        "noise": options.noise,
        "success": proportion_interval(sum(succeeded), n),
        "chosen_mode_counts": {str(m): chosen[m] for m in sorted(chosen)},
        "completed_mode_counts": {str(m): done_modes[m] for m in sorted(done_modes)},
        "completed_mode_entropy_bits": entropy_bits(list(done_modes.values())),
        "mean_episode_length": steps / n,
        # The expert's own time included; environment steps dominate it.
        "ms_per_step": 1000 * wall / max(steps, 1),
        "wall_seconds": wall,
    }
    if options.failures:
        report["failed_seeds"] = [
            e.seed for e, ok in zip(episodes, succeeded, strict=True) if not ok
        ]
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
