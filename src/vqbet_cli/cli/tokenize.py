"""`vqbet tokenize`: train the residual-VQ action tokenizer."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Train the residual-VQ action tokenizer on an episode store.

{NOT_YET}

Example: vqbet tokenize --data kitchen.zarr --codebook-size 16 --layers 2 --chunk 1"""


def register(app: typer.Typer) -> None:
    app.command("tokenize", help=HELP)(tokenize)


def tokenize(
    data: Path = typer.Option(..., "--data", help="Episode store to train on."),
    run: Path = typer.Option(None, "--run", help="Run directory for the artefacts."),
    config: Path = typer.Option(None, "--config", help="Tokenizer config (YAML)."),
    codebook_size: int = typer.Option(16, "--codebook-size", help="Codes per layer (K)."),
    layers: int = typer.Option(2, "--layers", help="Residual layers (N_q)."),
    chunk: int = typer.Option(1, "--chunk", help="Action chunk length (n)."),
    steps: int = typer.Option(None, "--steps", help="Training steps."),
    device: str = typer.Option("auto", "--device", help="cpu, cuda, mps or auto."),
) -> None:
    raise not_available("tokenize", "the residual-VQ tokenizer is planned for the next release")
