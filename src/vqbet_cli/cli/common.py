"""What every command module shares: consoles, progress bars, JSON output, option help."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from vqbet_cli.console import err, out

__all__ = ["err", "out", "print_json", "progress_bar"]


def print_json(payload: Any) -> None:
    """Machine-readable output: one JSON document on stdout."""
    sys.stdout.write(json.dumps(payload, indent=2, default=_json_default) + "\n")


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "__fspath__"):
        return str(value)
    raise TypeError(f"cannot serialise {type(value).__name__}")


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


MASK_HELP = "Sample only code combinations the training data used (VQ-BeT; default: the policy's)."


def command_line() -> str:
    """The command as the user typed it, quoted for a shell (for reports)."""
    import shlex
    import sys

    return " ".join(["vqbet", *(shlex.quote(a) for a in sys.argv[1:])])
