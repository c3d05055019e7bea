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


# The metrics that sum a model up, per environment, in the order shown: Kitchen's p1/p2
# count tasks, not blocks, and its quality is the mean number of tasks and all four (p4).
HEADLINE_METRICS: dict[str, tuple[str, ...]] = {"kitchen": ("tasks_mean", "p4")}
DEFAULT_HEADLINE_METRICS = ("final_coverage", "p1", "p2")
# The key each environment's eval gives the entropy of its behaviour modes under.
ENTROPY_KEYS = ("mode_entropy_bits", "entropy_bits")


def _headline(card: dict[str, Any]) -> str:
    evaluation = card.get("eval", {})
    keys = HEADLINE_METRICS.get(card.get("env", ""), DEFAULT_HEADLINE_METRICS)
    shown = [
        f"{key} {evaluation[key]['mean']:.3f}"
        for key in keys
        if isinstance(evaluation.get(key), dict)
    ]
    entropy_key = next((key for key in ENTROPY_KEYS if key in evaluation), None)
    if entropy_key is not None:
        shown.append(f"entropy {evaluation[entropy_key]:.2f} bits")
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
