"""How many cores this process may use and how many other tasks are running on them now.

Light (no torch), so the command modules can import it at their top and `--help` stays fast.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

LOADAVG = Path("/proc/loadavg")
SAMPLES = 3  # reads of the run queue, a few ms apart: one read can catch a passing task
SAMPLE_GAP_S = 0.005


def usable_cores() -> int:
    """Cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def tasks_running_elsewhere() -> int | None:
    """How many tasks other than this process are running now (the fewest of a few reads of
    the kernel's run queue); None where the system does not say (not Linux)."""
    counts: list[int] = []
    for index in range(SAMPLES):
        try:
            fields = LOADAVG.read_text().split()
            running = int(fields[3].split("/")[0])
        except (OSError, IndexError, ValueError):
            return None
        counts.append(running - 1)  # the reading process is running too
        if index + 1 < SAMPLES:
            time.sleep(SAMPLE_GAP_S)
    return min(counts)


def busy_cores() -> tuple[int, int] | None:
    """(tasks running elsewhere, usable cores) where other work takes every core, else None."""
    others, cores = tasks_running_elsewhere(), usable_cores()
    if others is None or others < cores:
        return None
    return others, cores
