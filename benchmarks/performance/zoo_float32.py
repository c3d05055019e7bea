"""Re-measure zoo cards at the float32 default against their float64 figures.

For each zoo model, runs each evaluation its folder records (zoo/NAME/eval/*.json, written
in float64 when the card was made) again with the same command in float32 (the default
dtype and backend), and reports every interval metric: the card's mean and 95% interval,
the float32 mean and interval, and whether the float32 mean lies in the card's interval.
Prints one JSON line per evaluation; the float32 evaluations themselves are written where
`vqbet eval` writes them (eval/zoo-NAME/).

    python benchmarks/performance/zoo_float32.py pusht blockpush kitchen
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ZOO = Path("zoo")


def float32_command(command: str, name: str) -> list[str]:
    """The card's evaluation command, run at the float32 default, printing JSON; a command
    that evaluated the run the model came from evaluates the zoo model instead."""
    words = shlex.split(command)
    if words[:2] != ["vqbet", "eval"]:
        raise SystemExit(f"not an evaluation command: {command}")
    drop = {"--json", "--plots", "--no-plots"}
    kept, skip = [], False
    for word in words[2:]:
        if skip:
            skip = False
            continue
        if word in ("--dtype", "--run"):
            skip = True
            if word == "--run":
                kept += ["--policy", f"zoo:{name}"]
            continue
        if word not in drop:
            kept.append(word)
    return [sys.executable, "-m", "vqbet_cli", "eval", *kept, "--no-plots", "--json"]


def interval_metrics(metrics: dict[str, Any]) -> dict[str, dict[str, float]]:
    return {k: v for k, v in metrics.items() if isinstance(v, dict) and "ci95_low" in v}


def _interval(metric: dict[str, float]) -> list[float]:
    return [round(metric[key], 4) for key in ("mean", "ci95_low", "ci95_high")]


def compare(card: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    rows = {}
    for name, old in interval_metrics(card).items():
        if name not in new:
            continue
        value = new[name]
        rows[name] = {
            "float64": _interval(old),
            "float32": _interval(value),
            "within": old["ci95_low"] <= value["mean"] <= old["ci95_high"],
        }
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="+")
    args = parser.parse_args()
    report = []
    for name in args.names:
        for path in sorted((ZOO / name / "eval").glob("*.json")):
            card = json.loads(path.read_text())
            command = float32_command(card["command"], name)
            start = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                raise SystemExit(f"{' '.join(command)}: {done.stderr.strip()[-300:]}")
            new = json.loads(done.stdout)
            report.append(
                {
                    "zoo": name,
                    "card": str(path),
                    "command": " ".join(command[2:]).replace("vqbet_cli", "vqbet", 1),
                    "card_dtype": card.get("inference_dtype", "float64"),
                    "dtype": new["inference_dtype"],
                    "backend": new["inference_backend"],
                    "wall_s": round(time.perf_counter() - start, 1),
                    "metrics": compare(card, new),
                }
            )
            print(json.dumps(report[-1]), flush=True)


if __name__ == "__main__":
    main()
