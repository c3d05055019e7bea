"""Success of an environment's scripted expert over seeded episodes, how its modes spread,
and the environment's step time, for any registered environment with an expert.

Episode i is `vqbet data collect`'s episode of seed S+i (collect.episodes.run_expert_episode:
the environment reset with that seed, the expert made from a generator of it). An episode
counts as a success when the environment reports success in the mode the expert chose
(for experts without modes, success alone). The environment's own step time comes from
replaying the first episode's recorded actions with nothing else timed. Prints one JSON
object.

    python benchmarks/experts/expert_success.py --env ur3blockpush [--episodes 1000]
        [--seed 0] [--noise 0.0] [--workers 1] [--failures]
"""

from __future__ import annotations

import argparse
import functools
import json
import multiprocessing
import time
from collections import Counter

import numpy as np

from vqbet_cli.collect.episodes import run_expert_episode
from vqbet_cli.envs.registry import make_env
from vqbet_cli.stats import entropy_bits, proportion_interval


def env_step_ms(env_name: str, seed: int, actions: np.ndarray) -> float:
    """The median time of one `env.step` (ms) over `actions` replayed from reset(seed)."""
    env = make_env(env_name)
    env.reset(seed=seed)
    times = []
    for action in actions:
        start = time.perf_counter()
        *_, terminated, truncated, _ = env.step(action)
        times.append(time.perf_counter() - start)
        if terminated or truncated:
            break
    env.close()
    return 1000 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise", type=float, default=0.0)
    parser.add_argument("--workers", type=int, default=1, help="episodes run in parallel")
    parser.add_argument("--failures", action="store_true", help="list the failed seeds")
    options = parser.parse_args()
    start = time.perf_counter()
    seeds = [options.seed + i for i in range(options.episodes)]
    run = functools.partial(run_expert_episode, options.env, noise=options.noise)
    if options.workers > 1:
        with multiprocessing.get_context("spawn").Pool(options.workers) as pool:
            episodes = pool.map(run, seeds, chunksize=8)
    else:
        episodes = [run(seed) for seed in seeds]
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
        # The expert's own time included, per worker.
        "ms_per_step": 1000 * wall * options.workers / max(steps, 1),
        "workers": options.workers,
        "env_step_ms_median": env_step_ms(options.env, episodes[0].seed, episodes[0].actions),
        "wall_seconds": wall,
    }
    if options.failures:
        report["failed_seeds"] = [
            e.seed for e, ok in zip(episodes, succeeded, strict=True) if not ok
        ]
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
