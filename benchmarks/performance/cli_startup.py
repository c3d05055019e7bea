"""Start-up time of `vqbet --help` and of every subcommand's `--help`.

Runs each command N times in fresh interpreter processes and prints the median and the
worst median, so the "help answers in under 1 s" target is checked on a real machine
without putting timings in the test suite.

    python benchmarks/performance/cli_startup.py [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

COMMANDS = [
    [],
    ["data"],
    ["data", "inspect"],
    ["data", "validate"],
    ["data", "import"],
    ["data", "download"],
    ["data", "replay"],
    ["data", "collect"],
    ["tokenize"],
    ["train"],
    ["eval"],
    ["rollout"],
    ["ablate"],
    ["benchmark"],
    ["deploy"],
    ["zoo"],
    ["zoo", "list"],
    ["quickstart"],
]


def time_help(args: list[str], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "vqbet_cli", *args, "--help"], check=True, capture_output=True
        )
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    options = parser.parse_args()
    results = {
        " ".join(["vqbet", *c, "--help"]): statistics.median(time_help(c, options.repeats))
        for c in COMMANDS
    }
    if options.json:
        print(json.dumps({"median_s": results, "worst_median_s": max(results.values())}, indent=2))
        return
    for name, seconds in results.items():
        print(f"{seconds * 1000:7.0f} ms  {name}")
    print(f"worst median: {max(results.values()) * 1000:.0f} ms over {len(results)} commands")


if __name__ == "__main__":
    main()
