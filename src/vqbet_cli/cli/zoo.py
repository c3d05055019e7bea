"""`vqbet zoo`: trained models shipped with the package."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import typer

from vqbet_cli.cli.common import out, print_json

app = typer.Typer(
    help="Trained models shipped with the package; use one anywhere a policy is taken as "
    "zoo:NAME.\n\nExample: vqbet zoo list",
    no_args_is_help=True,
)
CARD = "card.json"  # zoo_export.CARD, named here so that --help imports no torch


def _models() -> dict[str, dict]:
    from vqbet_cli.models.policy import zoo_root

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


# ----- verify -------------------------------------------------------------------------------
# Every model holds these artefact folders; any other folder of it holding a manifest or
# weights (a best checkpoint, say) is an artefact folder too.
REQUIRED_ARTEFACTS = ("tokenizer", "policy")
EVAL = "eval"

VERIFY_HELP = """Check every shipped artefact of the zoo's models (or of one) against its manifest.

Each artefact folder (tokenizer/, policy/, and any other holding a manifest or weights) is
checked file by file against its manifest.json: a missing file, a sha256 that does not match
and a file the manifest does not list are problems (hidden files are ignored). card.json
must name the hashes of the shipped policy and tokenizer, the policy must name its
tokenizer, and each evaluation in eval/ must be of the shipped policy. Other files of a
model (its config, make.sh, a README) are not artefacts and are not checked. Exits 4 if
anything does not match.

Example: vqbet zoo verify pusht"""


@dataclass
class FolderCheck:
    """One part of a zoo model, how many files it holds and what is wrong with it."""

    folder: str
    files: int
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _model_folders() -> dict[str, Path]:
    """Every folder of the zoo that looks like a model (a policy or a card), by name."""
    from vqbet_cli.models.policy import zoo_root

    root = zoo_root()
    folders = sorted(root.iterdir()) if root.is_dir() else []
    return {
        folder.name: folder
        for folder in folders
        if not folder.name.startswith(".")
        and ((folder / "policy").is_dir() or (folder / CARD).is_file())
    }


def verify_model(model: Path) -> list[FolderCheck]:
    """Every check of one zoo model: its artefact folders, its card, its evaluations."""
    artefacts = {name: _check_artefact(model, name) for name in _artefact_folders(model)}
    hashes = {
        name: manifest.get("content_hash") for name, (manifest, _) in artefacts.items() if manifest
    }
    _check_policy_tokenizer(artefacts)
    checks = [check for _, check in artefacts.values()]
    checks.append(_check_card(model, hashes))
    if (model / EVAL).is_dir():
        checks.append(_check_evaluations(model / EVAL, hashes.get("policy")))
    return checks


def _artefact_folders(model: Path) -> list[str]:
    """The required artefact folders, then every other folder holding a manifest or weights."""
    from vqbet_cli.artifacts import MANIFEST

    found = [
        folder.relative_to(model).as_posix()
        for folder in sorted(model.rglob("*"))
        if folder.is_dir()
        and not any(part.startswith(".") for part in folder.relative_to(model).parts)
        and ((folder / MANIFEST).is_file() or any(folder.glob("*.safetensors")))
    ]
    return [*REQUIRED_ARTEFACTS, *(name for name in found if name not in REQUIRED_ARTEFACTS)]


def _check_artefact(model: Path, name: str) -> tuple[dict | None, FolderCheck]:
    from vqbet_cli.artifacts import manifest_problems

    folder = model / name
    if not folder.is_dir():
        return None, FolderCheck(name, 0, [f"{name}/ is missing"])
    kind = name if name in REQUIRED_ARTEFACTS else None
    manifest, problems = manifest_problems(folder, kind)
    files = len(manifest["files"]) if manifest else 0
    return manifest, FolderCheck(name, files, problems)


def _check_policy_tokenizer(artefacts: dict[str, tuple[dict | None, FolderCheck]]) -> None:
    """The policy must name the tokenizer shipped beside it (loading refuses any other)."""
    policy, policy_check = artefacts["policy"]
    tokenizer, _ = artefacts["tokenizer"]
    if policy is None or tokenizer is None or policy.get("tokenizer_hash") is None:
        return
    if policy["tokenizer_hash"] != tokenizer.get("content_hash"):
        policy_check.problems.append(
            f"trained with tokenizer {policy['tokenizer_hash'][:12]}, not the one shipped "
            f"beside it ({str(tokenizer.get('content_hash'))[:12]})"
        )


def _check_card(model: Path, hashes: dict[str, str | None]) -> FolderCheck:
    """The card must describe the artefacts shipped with it."""
    card = _read_json_or_none(model / CARD)
    if card is None:
        return FolderCheck(CARD, 0, [f"{CARD} is missing or not valid JSON"])
    problems = []
    for stage in REQUIRED_ARTEFACTS:
        named, shipped = card.get(f"{stage}_hash"), hashes.get(stage)
        if named is not None and shipped is not None and named != shipped:
            problems.append(
                f"names {stage} {named[:12]}, but the shipped {stage} is {shipped[:12]}"
            )
    return FolderCheck(CARD, 1, problems)


def _check_evaluations(folder: Path, policy_hash: str | None) -> FolderCheck:
    """eval/ holds evaluation records (no manifest): each must be of the shipped policy."""
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    problems = []
    for path in files:
        record = _read_json_or_none(path)
        if record is None:
            problems.append(f"{path.name} is not valid JSON")
        elif policy_hash and record.get("policy_hash") not in (None, policy_hash):
            problems.append(
                f"{path.name} evaluated policy {str(record['policy_hash'])[:12]}, not the "
                f"shipped one ({policy_hash[:12]})"
            )
    return FolderCheck(EVAL, len(files), problems)


def _read_json_or_none(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        content = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return content if isinstance(content, dict) else None


@app.command("verify", help=VERIFY_HELP)
def verify(
    name: str = typer.Argument(None, help="Model name (default: every model).", show_default=False),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    from vqbet_cli.errors import ArtifactError, UnknownNameError

    models = _model_folders()
    if name is not None:
        key = name.removeprefix("zoo:")
        if key not in models:
            raise UnknownNameError("zoo model", key, list(models))
        models = {key: models[key]}
    if not models:
        from vqbet_cli.models.policy import zoo_root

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
