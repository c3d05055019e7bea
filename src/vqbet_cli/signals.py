"""SIGTERM handled as Ctrl-C, so `kill`, a job scheduler's stop or a closing session leaves
the same valid artefacts an interrupt does (a checkpoint at the step reached, the finished
episodes of a collection, a stopped robot and a closed recording)."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt in this process.

    Worker processes forked inside the block inherit the handler; in them SIGTERM keeps its
    default effect, since their parent stops them that way (a pool's terminate())."""
    owner = os.getpid()

    def handler(signum: int, frame: FrameType | None) -> None:
        if os.getpid() != owner:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise KeyboardInterrupt("terminated")

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# What the libraries that start other processes take over (torch's elastic launcher handles
# all four; ray.init, SIGTERM).
LAUNCHER_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT)


@contextmanager
def handlers_restored(signums: tuple[int, ...] = LAUNCHER_SIGNALS) -> Iterator[None]:
    """Within the block a library may install its own signal handlers (Ray, torch's
    elastic launcher); after it, this process's own are back (`sigterm_as_interrupt`)."""
    try:
        saved = {signum: signal.getsignal(signum) for signum in signums}
    except ValueError:  # not the main thread: nothing can change them
        yield
        return
    try:
        yield
    finally:
        for signum, handler in saved.items():
            if handler is not None:
                signal.signal(signum, handler)
