"""`vqbet deploy`: closed-loop control of a real or simulated robot."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Run a policy closed loop on a robot (Hello Robot Stretch, or sim:<env>).

{NOT_YET}

Example: vqbet deploy --robot stretch --policy runs/stretch --device cpu --hz 10"""


def register(app: typer.Typer) -> None:
    app.command("deploy", help=HELP)(deploy)


def deploy(
    robot: str = typer.Option(..., "--robot", help="stretch or sim:<env>."),
    policy: Path = typer.Option(None, "--policy", help="Run directory or zoo name."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or auto."),
    hz: float = typer.Option(10.0, "--hz", help="Control rate."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Compute actions, send none."),
    yes: bool = typer.Option(False, "--yes", help="Skip the confirmation prompt."),
) -> None:
    raise not_available("deploy", "robot deployment is planned for a later release")
