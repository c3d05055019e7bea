"""`vqbet rollout`: run a policy and record or render its episodes."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Roll a policy out in an environment and render the episodes to a video.

{NOT_YET}

Example: vqbet rollout --policy runs/pusht --env pusht --episodes 4 --video out.mp4"""


def register(app: typer.Typer) -> None:
    app.command("rollout", help=HELP)(rollout)


def rollout(
    policy: Path = typer.Option(None, "--policy", help="Run directory or zoo name."),
    env: str = typer.Option(None, "--env", help="Environment name."),
    episodes: int = typer.Option(1, "--episodes", help="Number of episodes."),
    video: Path = typer.Option(None, "--video", help="Write a video (.mp4 or .gif)."),
    seed: int = typer.Option(0, "--seed", help="First environment seed."),
) -> None:
    raise not_available("rollout", "rollouts come with the policy in the next release")
