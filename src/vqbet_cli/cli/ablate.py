"""`vqbet ablate`: train and compare variants of a run's configuration."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Train variants of a run (the paper's ablations) with the same budget and compare them.

{NOT_YET}

Example: vqbet ablate --no-residual --beta 1"""


def register(app: typer.Typer) -> None:
    app.command("ablate", help=HELP)(ablate)


def ablate(
    run: Path = typer.Option(None, "--run", help="Base run (default: the newest)."),
    no_residual: bool = typer.Option(False, "--no-residual", help="Single-layer VQ."),
    beta: float = typer.Option(None, "--beta", help="Weight of the secondary code loss."),
    no_offset: bool = typer.Option(False, "--no-offset", help="Without the offset head."),
    chunk: int = typer.Option(None, "--chunk", help="Action chunk length."),
    autoregressive: bool = typer.Option(False, "--autoregressive", help="Autoregressive codes."),
    codebook_size: int = typer.Option(None, "--codebook-size", help="Codes per layer."),
    seeds: int = typer.Option(3, "--seeds", help="Seeds per variant."),
    steps: int = typer.Option(None, "--steps", help="Training steps per variant."),
) -> None:
    raise not_available("ablate", "ablations need the policy, planned for a later release")
