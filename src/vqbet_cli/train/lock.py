"""One training at a time in a run directory: an exclusive lock on `run/.lock`.

The lock is an flock(2) on a file inside the run, taken without waiting. The system
releases it when its holder ends, however it ends (SIGKILL and power cuts included), so
a killed training never leaves a stale lock that a user would have to remove. The file
holds the holder's process id, for the message the next training gets; it stays in place
between trainings (deleting it could let two processes lock two different files).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from vqbet_cli.artifacts.runs import LOCK_FILE
from vqbet_cli.errors import UsageError

try:
    import fcntl
except ImportError:  # Windows: no flock; trainings are not guarded against each other there
    fcntl = None  # type: ignore[assignment]


@contextlib.contextmanager
def run_lock(run: Path) -> Iterator[None]:
    """Hold `run`'s lock within the block, making the run's folder if need be; refuse at
    once, changing nothing in the run, when another process holds it."""
    if fcntl is None:
        yield
        return
    fd = _acquire(Path(run))
    try:
        yield
    finally:
        os.close(fd)  # closing the last descriptor releases the lock


def lock_holder(run: Path) -> int | None:
    """The process id recorded by the last process that locked `run`, if any."""
    try:
        text = (Path(run) / LOCK_FILE).read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _acquire(run: Path) -> int:
    path = run / LOCK_FILE
    while True:
        run.mkdir(parents=True, exist_ok=True)  # again, should a failed run's clean-up race us
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise UsageError(_refusal(run)) from None
        except BaseException:
            os.close(fd)
            raise
        if _still_in_place(fd, path):
            break
        os.close(fd)  # the file was replaced after we opened it: lock the one there now
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def _still_in_place(fd: int, path: Path) -> bool:
    """Whether the locked descriptor is still the file at `path` (not removed or replaced
    between our open and our lock, as a failed run's clean-up does)."""
    try:
        on_disk = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (held.st_dev, held.st_ino) == (on_disk.st_dev, on_disk.st_ino)


def _refusal(run: Path) -> str:
    pid = lock_holder(run)
    holder = f" (pid {pid})" if pid is not None else ""
    return (
        f"{run}: another training{holder} is using this run; wait for it to finish,"
        " or train into another --run"
    )
