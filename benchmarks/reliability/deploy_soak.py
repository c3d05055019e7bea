"""A long deployment in simulation: is memory flat, is the period steady, does it stop?

Runs `vqbet deploy --robot sim:pusht --policy zoo:pusht --hz 10 --duration D --record ...`
as a child process for D seconds of real time (the default is one hour), samples the resident
memory of the deployment and of its child processes (the recording's writer and
multiprocessing's helper) every few seconds, and at the end
checks the recording: it must validate and hold every step the summary counts. Writes one
JSON report with the memory at start and end and its slope (MB per hour, a least-squares fit
after the first minute, when imports and the first episodes have settled), the period and its
jitter p99, every episode's stop reason, and the recording's state.

Usage: python benchmarks/reliability/deploy_soak.py --duration 3600 --out runs/soak
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

# Episode endings a soak expects: the scene finished (success or its step limit).
EXPECTED_REASONS = {"done"}


def rss_mb(pid: int) -> float | None:
    """Resident memory of a process, or None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except FileNotFoundError:
        return []
    return [int(p) for p in text.split()]


def slope_mb_per_hour(times: list[float], values: list[float], skip_s: float) -> float | None:
    keep = [(t, v) for t, v in zip(times, values, strict=True) if t >= skip_s]
    if len(keep) < 3:
        return None
    t, v = np.array(keep).T
    return float(np.polyfit(t / 3600.0, v, 1)[0])


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0, help="seconds of deployment")
    parser.add_argument("--hz", type=float, default=10.0)
    parser.add_argument("--policy", default="zoo:pusht")
    parser.add_argument("--robot", default="sim:pusht")
    parser.add_argument("--every", type=float, default=5.0, help="memory sample interval (s)")
    parser.add_argument("--out", type=Path, default=Path("runs/soak"))
    args = parser.parse_args()

    args.out.mkdir(parents=True, exist_ok=True)
    recording = args.out / "soak.zarr"
    command = [
        "vqbet", "deploy", "--robot", args.robot, "--policy", args.policy,
        "--hz", str(args.hz), "--duration", str(args.duration), "--episodes", "1000000",
        "--yes", "--record", str(recording), "--force", "--json",
    ]  # fmt: skip
    started = time.time()
    with (
        open(args.out / "summary.json", "w") as summary_file,
        open(args.out / "stderr.log", "w") as stderr_file,
    ):
        proc = subprocess.Popen(command, stdout=summary_file, stderr=stderr_file)
        samples: list[dict[str, float]] = []
        while proc.poll() is None:
            main_mb = rss_mb(proc.pid)
            helpers = [mb for c in children(proc.pid) if (mb := rss_mb(c)) is not None]
            if main_mb is not None and main_mb > 1:  # not in its first milliseconds
                samples.append(
                    {
                        "t": round(time.time() - started, 1),
                        "deploy_mb": round(main_mb, 2),
                        "children_mb": round(sum(helpers), 2),
                    }
                )
            time.sleep(args.every)
    wall = time.time() - started
    summary = json.loads((args.out / "summary.json").read_text() or "{}")

    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.data.validate import validate_store

    problems = validate_store(recording) if recording.exists() else ["no recording"]
    stored_steps = EpisodeStore.open(recording).n_steps if not problems else None
    reasons = Counter(e["reason"] for e in summary.get("per_episode", []))
    times = [s["t"] for s in samples]
    report = {
        "command": " ".join(command),
        "date": time.strftime("%Y-%m-%d", time.gmtime(started)),
        "host": cpu_model(),
        "cores": os.cpu_count(),
        "exit_code": proc.returncode,
        "wall_s": round(wall, 1),
        "episodes": summary.get("episodes"),
        "steps": summary.get("steps"),
        "memory": {
            "deploy_mb_start": samples[0]["deploy_mb"] if samples else None,
            "deploy_mb_after_1_min": next((s["deploy_mb"] for s in samples if s["t"] >= 60), None),
            "deploy_mb_end": samples[-1]["deploy_mb"] if samples else None,
            "deploy_mb_peak": max((s["deploy_mb"] for s in samples), default=None),
            "deploy_slope_mb_per_hour": slope_mb_per_hour(
                times, [s["deploy_mb"] for s in samples], 60.0
            ),
            "children_mb_end": samples[-1]["children_mb"] if samples else None,
            "children_slope_mb_per_hour": slope_mb_per_hour(
                times, [s["children_mb"] for s in samples], 60.0
            ),
        },
        "period_ms": summary.get("period_ms"),
        "jitter_ms_p99": summary.get("jitter_ms_p99"),
        "inference_ms": summary.get("inference_ms"),
        "deadline_misses": summary.get("deadline_misses"),
        "stopped_by": summary.get("stopped_by"),
        "stop_reasons": dict(reasons),
        "unexplained_stops": sum(n for r, n in reasons.items() if r not in EXPECTED_REASONS),
        "recording": {
            "path": str(recording),
            "problems": problems,
            "steps": stored_steps,
            "complete": stored_steps is not None and stored_steps == summary.get("steps"),
        },
        "samples": samples,
    }
    (args.out / "soak.json").write_text(json.dumps(report, indent=1) + "\n")
    brief = {k: v for k, v in report.items() if k != "samples"}
    print(json.dumps(brief, indent=1))
    sys.exit(0 if proc.returncode == 0 and report["recording"]["complete"] else 1)


if __name__ == "__main__":
    main()
