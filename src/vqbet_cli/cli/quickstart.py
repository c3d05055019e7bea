"""`vqbet quickstart`: the whole pipeline on the embedded default task, in minutes."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Collect demos, tokenize, train and evaluate on the embedded default task.

{NOT_YET} Until then the README's first command replays the PushT demos.

Example: vqbet quickstart --out quickstart/"""


def register(app: typer.Typer) -> None:
    app.command("quickstart", help=HELP)(quickstart)


def quickstart(
    out: Path = typer.Option(Path("quickstart"), "--out", help="Folder for every artefact."),
    full: bool = typer.Option(False, "--full", help="The paper-sized run instead."),
) -> None:
    raise not_available("quickstart", "the embedded default task is planned for a later release")
