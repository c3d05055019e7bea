"""`vqbet zoo`: trained models shipped with the package."""

from __future__ import annotations

import typer

from vqbet_cli.cli.common import NOT_YET, not_available

app = typer.Typer(
    help=f"Trained models shipped with the package. {NOT_YET}\n\nExample: vqbet zoo list",
    no_args_is_help=True,
)


@app.command("list", help=f"List the models in the zoo.\n\n{NOT_YET}\n\nExample: vqbet zoo list")
def list_models() -> None:
    raise not_available("zoo list", "no trained model ships with this version")


@app.command(
    "show",
    help=f"Show a zoo model's config and metrics.\n\n{NOT_YET}\n\nExample: vqbet zoo show pusht",
)
def show(name: str = typer.Argument(..., help="Model name.", show_default=False)) -> None:
    raise not_available("zoo show", "no trained model ships with this version")
