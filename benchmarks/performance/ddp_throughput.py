"""Policy training throughput on one process against several (`vqbet train --nproc`).

Trains the zoo:pusht recipe's tokenizer once, then the policy stage for `--steps` steps in
each arm, the arms alternating `--repeats` times so that a drift of the host's speed falls
on both: `1x2` (one process, 2 torch threads) and `2x1` (two processes, 1 thread each).
Prints each arm's median samples/s (the loop's own count, all processes together), the
ratio, and whether every process of each distributed training ended with the same weights.

    python benchmarks/performance/ddp_throughput.py [--steps 400] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

DEMOS = Path("../shared/data/pusht/pusht_cchi_v7_replay.zarr")
DATA = Path("runs/data/pusht.zarr")
CONFIG = Path("zoo/pusht/train.yaml")
ROOT = Path("runs/ddp-throughput")
ARMS = {"1x2": ["--nproc", "1", "--threads", "2"], "2x1": ["--nproc", "2", "--threads", "1"]}


def vqbet(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "vqbet_cli", *args], check=True)


def train_arm(arm: str, repeat: int, steps: int) -> dict:
    run = ROOT / f"{arm}-{repeat}"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(ROOT / "base", run)
    vqbet(
        "train", "--stage", "gpt", "--run", str(run), "--config", str(CONFIG),
        "--steps", str(steps), "--device", "cpu", *ARMS[arm],
    )  # fmt: skip
    return json.loads((run / "policy" / "metrics.json").read_text())["training"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    options = parser.parse_args()
    if not DATA.exists():
        vqbet("data", "import", str(DEMOS), "--format", "diffusion-policy", "--out", str(DATA))
    if not (ROOT / "base" / "tokenizer" / "manifest.json").exists():
        shutil.rmtree(ROOT / "base", ignore_errors=True)
        vqbet(
            "train", "--stage", "vq", "--data", str(DATA), "--run", str(ROOT / "base"),
            "--config", str(CONFIG), "--device", "cpu",
        )  # fmt: skip
    rates: dict[str, list[float]] = {arm: [] for arm in ARMS}
    identical = []
    for repeat in range(options.repeats):
        for arm in ARMS:
            training = train_arm(arm, repeat, options.steps)
            rates[arm].append(training["samples_per_s"])
            if "rank_digests" in training:
                identical.append(len(set(training["rank_digests"])) == 1)
    medians = {arm: statistics.median(values) for arm, values in rates.items()}
    result = {
        "steps": options.steps,
        "samples_per_s": rates,
        "median_samples_per_s": medians,
        "ratio_2x1_over_1x2": round(medians["2x1"] / medians["1x2"], 3),
        "ranks_identical": all(identical) and bool(identical),
    }
    if options.json:
        print(json.dumps(result, indent=1))
        return
    for arm in ARMS:
        print(f"{arm}: median {medians[arm]:.0f} samples/s over {rates[arm]}")
    print(
        f"2x1 / 1x2: {result['ratio_2x1_over_1x2']}; ranks identical: {result['ranks_identical']}"
    )


if __name__ == "__main__":
    main()
