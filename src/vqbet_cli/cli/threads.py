"""torch's CPU threads for a command, and a note where other work already fills every core.

With every core taken, each of torch's intra-op threads waits for the others at every
parallel op: on a 2-core machine running a 2-thread training, a 2-episode PushT evaluation
took 220 s with torch's default threads and 5.4 s with one (docs/results.md).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from vqbet_cli.cli.common import err, require_at_least

LOADAVG = Path("/proc/loadavg")
THREADS_HELP = "torch CPU threads (default: torch's)."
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


def use_threads(threads: int | None) -> None:
    """Run torch on `threads` CPU threads; None keeps torch's default, with a note on stderr
    where other work already takes every core and that default is more than one thread.
    The count does not pick the actions: it is left to the user rather than chosen here."""
    import torch

    require_at_least(1, threads=threads)
    if threads is not None:
        torch.set_num_threads(threads)
        return
    if torch.get_num_threads() > 1:
        _note_if_busy(
            f"torch's {torch.get_num_threads()} threads will wait on each other, which can"
            " make this many times slower: pass --threads 1"
        )


def warn_if_busy_for_timing() -> None:
    """A note on stderr where other work takes every core: timings taken now are not a
    quiet machine's."""
    _note_if_busy("these timings will be slower and noisier than a quiet machine's")


def _note_if_busy(consequence: str) -> None:
    busy = busy_cores()
    if busy is not None:
        others, cores = busy
        err.print(
            f"note: other work keeps every core busy ({others} tasks running, {cores} cores);"
            f" {consequence}",
            highlight=False,
            soft_wrap=True,  # one line, whatever the terminal width
        )
