"""`vqbet train`: train the tokenizer and the GPT policy (and baselines)."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Train VQ-BeT: the tokenizer (--stage vq), the GPT policy (--stage gpt) or both.

{NOT_YET}

Example: vqbet train --stage gpt --run runs/pusht --steps 20000"""


def register(app: typer.Typer) -> None:
    app.command("train", help=HELP)(train)


def train(
    stage: str = typer.Option("all", "--stage", help="vq, gpt or all."),
    run: Path = typer.Option(None, "--run", help="Run directory."),
    data: Path = typer.Option(None, "--data", help="Episode store to train on."),
    config: Path = typer.Option(None, "--config", help="Training config (YAML)."),
    method: str = typer.Option(
        "vqbet", "--method", help="vqbet, bc, bet, diffusion-c, diffusion-t."
    ),
    steps: int = typer.Option(None, "--steps", help="Training steps."),
    batch_size: int = typer.Option(None, "--batch-size", help="Batch size."),
    device: str = typer.Option("auto", "--device", help="cpu, cuda, mps or auto."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the last checkpoint."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
) -> None:
    raise not_available(
        "train", "the GPT policy and its training loop are planned for the next release"
    )
