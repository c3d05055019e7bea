"""torch's CPU threads for a command, and a note where other work already fills every core.

With every core taken, each of torch's intra-op threads waits for the others at every
parallel op: on a 2-core machine running a 2-thread training, a 2-episode PushT evaluation
took 220 s with torch's default threads and 5.4 s with one (docs/results.md).
"""

from __future__ import annotations

from vqbet_cli.cli.common import err, require_at_least
from vqbet_cli.cpu_load import busy_cores

THREADS_HELP = "torch CPU threads (default: torch's)."


def use_threads(threads: int | None, dtype: str | None = None, backend: str | None = None) -> None:
    """Run torch on `threads` CPU threads; None keeps torch's default, with a note on stderr
    where other work already takes every core and that default is more than one thread.
    The count does not pick the actions: it is left to the user rather than chosen here.
    An inference `dtype` and `backend` are checked first: a command refused for its
    options says only why."""
    import torch

    require_at_least(1, threads=threads)
    if dtype is not None and backend is not None:
        from vqbet_cli.models.policy import check_inference_names

        check_inference_names(dtype, backend)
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
        )
