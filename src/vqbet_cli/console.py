"""The two consoles (results go to stdout, progress and errors to stderr) and the progress
bar that long work shows on stderr."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

out = Console(soft_wrap=True, width=None if sys.stdout.isatty() else 160)
# Notes and progress lines stay one line each, as errors do, whatever the terminal width.
err = Console(stderr=True, soft_wrap=True)


@contextmanager
def progress_bar(description: str, total: float | None, *, unit: str = "") -> Iterator[Any]:
    """A rich progress bar on stderr with rate and ETA; yields `advance(n)` and `update(done)`."""
    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn() if unit != "bytes" else TaskProgressColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=err, transient=True, disable=not err.is_terminal) as bar:
        task = bar.add_task(description, total=total)
        yield _ProgressHandle(bar, task)


class _ProgressHandle:
    def __init__(self, bar: Progress, task: Any) -> None:
        self._bar, self._task = bar, task

    def advance(self, amount: float = 1) -> None:
        self._bar.advance(self._task, amount)

    def update(self, completed: float, total: float | None = None) -> None:
        self._bar.update(self._task, completed=completed, total=total)


def command_line() -> str:
    """The command as the user typed it, quoted for a shell (for reports)."""
    import shlex
    import sys

    return " ".join(["vqbet", *(shlex.quote(a) for a in sys.argv[1:])])
