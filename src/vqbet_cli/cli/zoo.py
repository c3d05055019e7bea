"""`vqbet zoo`: trained models shipped with the package."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vqbet_cli.artifacts.zoo_verify import CARD
from vqbet_cli.cli.common import err, out, print_json

if TYPE_CHECKING:
    from vqbet_cli.artifacts.zoo_verify import FolderCheck

app = typer.Typer(
    help="Trained models shipped with the package; use one anywhere a policy is taken as "
    "zoo:NAME.\n\nExample: vqbet zoo list",
    no_args_is_help=True,
)


def _models() -> dict[str, dict]:
    from vqbet_cli.artifacts.zoo import zoo_root

    root = zoo_root()
    found = {}
    for folder in sorted(root.iterdir()) if root.is_dir() else []:
        card = folder / CARD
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
    from vqbet_cli.stats import metric_mean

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
    "artefacts, verified, and writes its card. Where the run's training data still is, "
    "unchanged, its outcome labels and some trajectories are packed too (data_side/), for "
    "`vqbet eval` to compare the model's outcomes with where the data is not.\n\n"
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
    from vqbet_cli.artifacts.policy import parse_checkpoint
    from vqbet_cli.artifacts.zoo_export import export_run

    export_run(
        run,
        dest,
        name=name,
        description=description,
        commands=command,
        evals=evals,
        force=force,
        checkpoint=parse_checkpoint(checkpoint),
        note=lambda line: err.print(line, highlight=False, markup=False),
    )
    out.print(f"wrote {dest}", highlight=False)


ADD_DATA_SIDE_HELP = """Pack a zoo model's training data side into it (for maintainers): every
episode's outcome label and the trajectories `vqbet eval` draws, into MODEL/data_side/ with
its manifest, so that evaluations compare the model's outcomes with its data's where the
data is not. `vqbet zoo add` does this itself when the data is there; this adds it to a
model packed without it. STORE must be the data the model was trained on: its fingerprint
must be the one the model's policy records (a store imported again gives the same one if it
holds the same arrays); any other is refused.

Example: vqbet zoo add-data-side zoo/pusht-image --data runs/data/pusht.zarr"""


@app.command("add-data-side", help=ADD_DATA_SIDE_HELP)
def add_data_side(
    model: str = typer.Argument(
        ..., help="The zoo model: its folder, or zoo:NAME.", show_default=False
    ),
    data: Path = typer.Option(..., "--data", help="The model's training data (episode store)."),
    force: bool = typer.Option(False, "--force", help="Replace a data side already there."),
) -> None:
    from vqbet_cli.artifacts.files import read_manifest
    from vqbet_cli.artifacts.zoo import resolve_policy_path
    from vqbet_cli.artifacts.zoo_export import policy_env
    from vqbet_cli.errors import ArtifactError, DataError
    from vqbet_cli.evaluate.packed_data import write_data_side

    folder = resolve_policy_path(model)
    policy = read_manifest(folder / "policy", "policy")  # the model's own files, verified
    env = policy_env(folder / "policy")
    if env is None:
        raise ArtifactError(f"{folder}: its policy names no environment")
    if not Path(data).exists():
        raise DataError(f"{data}: no such episode store")
    side = write_data_side(
        folder, Path(data), env, policy.get("data"), policy.get("data_fingerprint"), force
    )
    out.print(
        f"wrote {folder / 'data_side'}: the outcomes of {len(side.labels)} episodes of "
        f"{env} data (fingerprint {side.fingerprint[:12]})",
        highlight=False,
    )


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


# ----- verify -------------------------------------------------------------------------------
VERIFY_HELP = """Check every shipped artefact of the zoo's models (or of one) against its manifest.

Each artefact folder (tokenizer/, policy/, and any other holding a manifest or weights) is
checked file by file against its manifest.json: a missing file, a sha256 that does not match
and a file the manifest does not list are problems (hidden files are ignored). card.json
must name the hashes of the shipped policy and tokenizer, the policy must name its
tokenizer, and each evaluation in eval/ must be of the shipped policy; a packed data side
(data_side/) must be of the policy's training data and environment. Other files of a
model (its config, make.sh, a README) are not artefacts and are not checked. Exits 4 if
anything does not match.

Example: vqbet zoo verify pusht"""


@app.command("verify", help=VERIFY_HELP)
def verify(
    name: str = typer.Argument(None, help="Model name (default: every model).", show_default=False),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    from vqbet_cli.artifacts.zoo_verify import model_folders, verify_model
    from vqbet_cli.errors import ArtifactError, UnknownNameError

    models = model_folders()
    if name is not None:
        key = name.removeprefix("zoo:")
        if key not in models:
            raise UnknownNameError("zoo model", key, list(models))
        models = {key: models[key]}
    if not models:
        from vqbet_cli.artifacts.zoo import zoo_root

        raise ArtifactError(f"the zoo at {zoo_root()} holds no models")
    results = {key: verify_model(folder) for key, folder in models.items()}
    if as_json:
        print_json(_verify_json(models, results))
    else:
        _print_verify_table(results)
    failed = [
        (key, check, problem)
        for key, checks in results.items()
        for check in checks
        for problem in check.problems
    ]
    if failed:
        raise ArtifactError(_verify_failure(failed))


def _verify_json(models: dict[str, Path], results: dict[str, list[FolderCheck]]) -> dict:
    return {
        "ok": all(check.ok for checks in results.values() for check in checks),
        "models": [
            {
                "name": key,
                "path": str(models[key]),
                "ok": all(check.ok for check in checks),
                "folders": [
                    {"folder": c.folder, "files": c.files, "ok": c.ok, "problems": c.problems}
                    for c in checks
                ],
            }
            for key, checks in results.items()
        ],
    }


def _print_verify_table(results: dict[str, list[FolderCheck]]) -> None:
    from rich.table import Table
    from rich.text import Text

    table = Table("model", "folder", "files", "result")
    for key, checks in results.items():
        for check in checks:
            # Text, not markup: a file name may hold brackets.
            result = Text("ok", "green") if check.ok else Text("\n".join(check.problems), "red")
            table.add_row(f"zoo:{key}", check.folder, str(check.files), result)
    out.print(table)


def _verify_failure(failed: list[tuple[str, FolderCheck, str]]) -> str:
    """One line: how many problems, in which models, and the first of them."""
    key, check, problem = failed[0]
    names = ", ".join(dict.fromkeys(f"zoo:{k}" for k, _, _ in failed))
    count = f"{len(failed)} problem{'s' if len(failed) > 1 else ''}"
    return f"{count} in {names}; the first: zoo:{key} {check.folder}: {problem}"
