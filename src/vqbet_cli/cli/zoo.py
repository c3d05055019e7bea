"""`vqbet zoo`: trained models shipped with the package."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from vqbet_cli.cli.common import out, print_json

app = typer.Typer(
    help="Trained models shipped with the package; use one anywhere a policy is taken as "
    "zoo:NAME.\n\nExample: vqbet zoo list",
    no_args_is_help=True,
)


def _models() -> dict[str, dict]:
    from vqbet_cli.models.policy import zoo_root

    root = zoo_root()
    found = {}
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        card = folder / "card.json"
        if (folder / "policy").is_dir() and card.exists():
            found[folder.name] = {"path": str(folder), **json.loads(card.read_text())}
    return found


@app.command("list", help="List the models in the zoo.\n\nExample: vqbet zoo list")
def list_models(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    models = _models()
    if as_json:
        print_json(models)
        return
    if not models:
        out.print("the zoo is empty")
        return
    from rich.table import Table

    table = Table("name", "env", "description", "headline result")
    for name, card in models.items():
        table.add_row(
            f"zoo:{name}", card.get("env", "-"), card.get("description", ""), _headline(card)
        )
    out.print(table)


def _headline(card: dict[str, Any]) -> str:
    """The card's evaluation in its environment's headline metrics (the registry's, the
    ones `vqbet ablate` compares by): means of intervals, entropies in bits."""
    from vqbet_cli.envs.registry import ENVS
    from vqbet_cli.evaluate.stats import metric_mean

    spec = ENVS.get(card.get("env", ""))
    evaluation = card.get("eval", {})
    shown = []
    for key in spec.headline if spec is not None else ():
        if (value := metric_mean(evaluation.get(key))) is None:
            continue
        if key.endswith("entropy_bits"):
            shown.append(f"entropy {value:.2f} bits")
        else:
            shown.append(f"{key} {value:.3f}")
    return ", ".join(shown) or "-"


@app.command(
    "add",
    help="Package a trained run as a zoo model (for maintainers): copies its "
    "artefacts, verified, and writes its card.\n\n"
    "Example: vqbet zoo add runs/zoo-pusht --name pusht --out zoo/pusht "
    "--eval runs/zoo-pusht/eval/ID/metrics.json",
)
def add(
    run: Path = typer.Argument(..., help="The trained run.", show_default=False),
    name: str = typer.Option(..., "--name", help="Zoo name."),
    dest: Path = typer.Option(..., "--out", help="The zoo folder to write."),
    description: str = typer.Option("", "--description", help="One line about the model."),
    command: list[str] = typer.Option([], "--command", help="A command that made it (repeat)."),
    evals: list[Path] = typer.Option([], "--eval", help="An eval metrics.json (repeat)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing zoo folder."),
    checkpoint: str = typer.Option(
        None,
        "--checkpoint",
        help="Ship the policy of this training step, or `best` (the best evaluated), not the last.",
    ),
) -> None:
    from vqbet_cli.train.stages import parse_checkpoint
    from vqbet_cli.zoo_export import export_run

    export_run(
        run,
        dest,
        name=name,
        description=description,
        commands=command,
        evals=evals,
        force=force,
        checkpoint=parse_checkpoint(checkpoint),
    )
    out.print(f"wrote {dest}", highlight=False)


@app.command(
    "show",
    help="Show a zoo model's card: data, config, metrics and the commands "
    "that made it.\n\nExample: vqbet zoo show pusht",
)
def show(
    name: str = typer.Argument(..., help="Model name.", show_default=False),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    from vqbet_cli.errors import UnknownNameError

    models = _models()
    key = name.removeprefix("zoo:")
    if key not in models:
        raise UnknownNameError("zoo model", key, list(models))
    card = models[key]
    if as_json:
        print_json(card)
        return
    out.print_json(json.dumps(card))
