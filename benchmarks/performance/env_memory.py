"""Resident memory of one instance of each registered environment, measured.

For each environment, a fresh Python process imports it, makes and steps one instance
(the one-time cost: the module, shared libraries, model files), then makes `--count` more,
resets and steps each of them, and reads its resident set size (VmRSS) before and after:
the growth divided by `--count` is the cost of one more instance, the figure `vqbet eval`'s
default batch is sized by (`EnvSpec.memory_mb`). Closing and deleting them shows how much
comes back. Each environment runs in its own process so none inherits another's memory.

Usage: python benchmarks/performance/env_memory.py [--envs pusht,blockpush,kitchen] [--count 20]
       [--json results.json]
"""

from __future__ import annotations

import argparse
import gc
import json
import subprocess
import sys
from typing import Any

STEPS = 20  # a few steps, so memory allocated lazily on the first steps is counted


def rss_mb() -> float:
    """This process's resident set size, from /proc/self/status."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def exercise(env: Any, seed: int) -> None:
    env.reset(seed=seed)
    for _ in range(STEPS):
        env.step(env.action_space.sample())


def measure_one(env_name: str, count: int) -> dict[str, Any]:
    """One environment's costs, in this process (run it in a fresh one)."""
    from vqbet_cli.envs.registry import make_env

    start = rss_mb()
    first = make_env(env_name)
    exercise(first, 0)
    gc.collect()
    warm = rss_mb()
    more = [make_env(env_name) for _ in range(count)]
    for seed, env in enumerate(more, start=1):
        exercise(env, seed)
    gc.collect()
    full = rss_mb()
    for env in more:
        env.close()
    del env, more
    gc.collect()
    released = rss_mb()
    return {
        "env": env_name,
        "count": count,
        "first_instance_mb": round(warm - start, 1),
        "per_instance_mb": round((full - warm) / count, 1),
        "released_mb_per_instance": round((full - released) / count, 1),
        "rss_mb": {"start": round(start, 1), "one": round(warm, 1), "all": round(full, 1)},
    }


def measure_in_subprocess(env_name: str, count: int) -> dict[str, Any]:
    command = [sys.executable, __file__, "--one", env_name, "--count", str(count)]
    done = subprocess.run(command, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="pusht,blockpush,kitchen")
    parser.add_argument("--count", type=int, default=20, help="Instances beyond the first.")
    parser.add_argument("--json", default=None, help="Also write the results to this file.")
    parser.add_argument("--one", default=None, help=argparse.SUPPRESS)  # the child's env
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(measure_one(args.one, args.count)))
        return

    from vqbet_cli.envs.registry import get_spec

    results = [measure_in_subprocess(name, args.count) for name in args.envs.split(",")]
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)
            handle.write("\n")
    print(f"{'env':<10} {'MB/instance':>12} {'first':>8} {'released':>9} {'registered':>11}")
    for row in results:
        registered = get_spec(row["env"]).memory_mb
        print(
            f"{row['env']:<10} {row['per_instance_mb']:>12.1f} {row['first_instance_mb']:>8.1f}"
            f" {row['released_mb_per_instance']:>9.1f} {str(registered):>11}"
        )


if __name__ == "__main__":
    main()
