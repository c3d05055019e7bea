"""`vqbet tokenize`: train the residual-VQ action tokenizer."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.threads import THREADS_HELP

HELP = """Train the residual-VQ action tokenizer on an episode store.

Writes the tokenizer artefact into the run (weights, normaliser, config, metrics,
manifest); a new run under ./runs is made when --run is not given.

Example: vqbet tokenize --data pusht.zarr --run runs/pusht --chunk 5 --layers 2"""


def register(app: typer.Typer) -> None:
    app.command("tokenize", help=HELP)(tokenize)


def tokenize(
    data: Path = typer.Option(None, "--data", help="Episode store to train on."),
    run: Path = typer.Option(None, "--run", help="Run directory (default: a new one)."),
    config: Path = typer.Option(None, "--config", help="Run config (YAML)."),
    codebook_size: int = typer.Option(None, "--codebook-size", help="Codes per layer (K)."),
    layers: int = typer.Option(None, "--layers", help="Residual layers (N_q; 1 = plain VQ)."),
    chunk: int = typer.Option(None, "--chunk", help="Action chunk length (n)."),
    steps: int = typer.Option(None, "--steps", help="Training steps."),
    device: str = typer.Option("auto", "--device", help="cpu, cuda, mps or auto."),
    seed: int = typer.Option(None, "--seed", help="Random seed."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the last checkpoint."),
    threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
    force: bool = typer.Option(False, "--force", help="Replace an existing tokenizer."),
) -> None:
    from vqbet_cli.cli.train import run_stages

    run_stages(
        "vq",
        run=run,
        data=data,
        config=config,
        device=device,
        resume=resume,
        force=force,
        threads=threads,
        tokenizer={
            "codebook_size": codebook_size,
            "layers": layers,
            "chunk": chunk,
            "steps": steps,
            "seed": seed,
        },
    )
