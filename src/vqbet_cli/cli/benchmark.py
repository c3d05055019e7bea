"""`vqbet benchmark`: latency, throughput and training speed of every method."""

from __future__ import annotations

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

HELP = f"""Measure per-step latency, batch throughput, training speed and memory of each method.

{NOT_YET} Command-line start-up is measured by benchmarks/cli_startup.py.

Example: vqbet benchmark --methods vqbet,bc --device cpu --json"""


def register(app: typer.Typer) -> None:
    app.command("benchmark", help=HELP)(benchmark)


def benchmark(
    policy: str = typer.Option(None, "--policy", help="Run directory or zoo name."),
    methods: str = typer.Option("vqbet", "--methods", help="Comma-separated methods."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda, mps or auto."),
    threads: int = typer.Option(None, "--threads", help="torch threads."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    raise not_available("benchmark", "model benchmarks come with the models in a later release")
