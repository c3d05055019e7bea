"""`vqbet eval`: closed-loop evaluation of a policy in its environment."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Evaluate a trained policy in closed loop: success, coverage and behaviour diversity.

{NOT_YET}

Example: vqbet eval --policy runs/pusht --env pusht --episodes 50 --json"""


def register(app: typer.Typer) -> None:
    app.command("eval", help=HELP)(evaluate)


def evaluate(
    policy: Path = typer.Option(None, "--policy", help="Run directory or zoo name."),
    env: str = typer.Option(None, "--env", help="Environment name."),
    episodes: int = typer.Option(50, "--episodes", help="Number of rollouts."),
    seed: int = typer.Option(100000, "--seed", help="First environment seed."),
    device: str = typer.Option("auto", "--device", help="cpu, cuda, mps or auto."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    raise not_available("eval", "policy evaluation comes with the policy in the next release")
