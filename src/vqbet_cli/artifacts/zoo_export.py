"""The zoo: trained models shipped with the package, each a folder with a card.

A zoo entry holds `tokenizer/` and `policy/` exactly as training wrote them (minus
checkpoints), and `card.json`: what it is, what it was trained on, how, and how it scored.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vqbet_cli.artifacts.files import (
    atomic_directory,
    atomic_write_text,
    ensure_writable_target,
    read_manifest,
)
from vqbet_cli.artifacts.loader import SAMPLING_FILE
from vqbet_cli.artifacts.runs import POLICY, TOKENIZER
from vqbet_cli.errors import ArtifactError

CARD = "card.json"


def export_run(
    run: Path,
    dest: Path,
    *,
    name: str,
    description: str,
    commands: list[str],
    evals: list[Path],
    force: bool = False,
    checkpoint: int | str | None = None,
    note: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Copy a trained run's artefacts into a zoo folder and write its card.

    `checkpoint`: ship the policy as it was at that training step, or "best", instead of
    the last one. The run's training data, where it still is and unchanged, gives the
    folder its data side (`data_side/`, evaluate/packed_data.py): what `vqbet eval`
    compares the model's outcomes with where the data is not. `note` receives a line on
    the data side (packed, or why not).
    """
    import tempfile

    run = Path(run)
    read_manifest(run / TOKENIZER, TOKENIZER)  # verified before anything is copied
    with tempfile.TemporaryDirectory() as scratch:
        policy_dir = run / POLICY
        if checkpoint is not None:
            from vqbet_cli.artifacts.policy import save_checkpoint_policy

            policy_dir = Path(scratch) / POLICY
            save_checkpoint_policy(run, checkpoint, policy_dir)
        return _export(run, policy_dir, Path(dest), name, description, commands, evals, force, note)


def _export(
    run: Path,
    policy_dir: Path,
    dest: Path,
    name: str,
    description: str,
    commands: list[str],
    evals: list[Path],
    force: bool,
    note: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    policy_manifest = read_manifest(policy_dir, POLICY)
    policy_metrics = json.loads((policy_dir / "metrics.json").read_text())
    tok_metrics = json.loads((run / TOKENIZER / "metrics.json").read_text())
    run_manifest = read_manifest(run, "run", verify=False)
    card: dict[str, Any] = {
        "name": name,
        "description": description,
        "env": policy_env(policy_dir),
        "data": run_manifest.get("data"),
        "data_fingerprint": run_manifest.get("data_fingerprint"),
        "tokenizer_hash": run_manifest.get("tokenizer_hash"),
        "policy_hash": policy_manifest["content_hash"],
        "training": policy_metrics.get("training"),
        "tokenizer_training": tok_metrics.get("training"),
        "tokenizer_holdout": tok_metrics.get("holdout"),
        "commands": commands,
        "evaluations": [_eval_summary(Path(p)) for p in evals],
        "sampling": _sampling(run),
    }
    if card["evaluations"]:
        card["eval"] = card["evaluations"][0]
    # The folder may already hold the model's recipe (its config and script): only the
    # artefacts, the run config, the sampling recommendation and the card are written.
    ensure_writable_target(dest / CARD, force)
    for stage, source in ((TOKENIZER, run / TOKENIZER), (POLICY, policy_dir)):
        with atomic_directory(dest / stage, force=force) as tmp:
            # Training leftovers (checkpoints, the periodic-evaluation best) stay in the run.
            skipped = shutil.ignore_patterns("checkpoints", "best")
            shutil.copytree(source, tmp, dirs_exist_ok=True, ignore=skipped)
    for name in ("config.yaml", SAMPLING_FILE):
        if (run / name).exists():
            atomic_write_text(dest / name, (run / name).read_text())
    _pack_data_side(run, dest, card, note or (lambda _: None))
    atomic_write_text(dest / CARD, json.dumps(card, indent=2) + "\n")
    return card


def _pack_data_side(
    run: Path, dest: Path, card: dict[str, Any], note: Callable[[str], None]
) -> None:
    """Write dest/data_side/ from the run's training data, where it is and unchanged;
    without it, a data side left from a model of other data is removed."""
    from vqbet_cli.artifacts.runs import locate_data
    from vqbet_cli.errors import DataError
    from vqbet_cli.evaluate.packed_data import DATA_SIDE, packed_fingerprint, write_data_side

    recorded, fingerprint = card["data"], card["data_fingerprint"]
    store = locate_data(recorded, run)
    why = None
    if store is None:
        why = f"its training data ({recorded or 'unrecorded'}) is not here"
    elif card["env"] is None:
        why = "its policy names no environment"
    else:
        try:
            side = write_data_side(dest, store, card["env"], recorded, fingerprint, force=True)
        except DataError as exc:
            why = str(exc)
        else:
            note(
                f"packed the outcomes of its training data ({len(side.labels)} episodes) "
                f"into {dest / DATA_SIDE}"
            )
            return
    old = dest / DATA_SIDE
    if old.is_dir() and fingerprint and packed_fingerprint(old) == fingerprint:
        note(f"note: {why}; the data side already in {old} is of that data and is kept")
        return
    if old.is_dir():
        shutil.rmtree(old)
    note(
        f"note: {why}, so no data side is packed; "
        f"`vqbet zoo add-data-side {dest} --data STORE` adds one"
    )


def _sampling(run: Path) -> dict[str, Any]:
    from vqbet_cli.artifacts.loader import default_sampling

    return vars(default_sampling(run))


def policy_env(policy_dir: Path) -> str | None:
    from vqbet_cli.config import load_yaml

    return load_yaml(policy_dir / "config.yaml").get("env")


def _eval_summary(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ArtifactError(f"{path}: no such evaluation (a metrics.json written by vqbet eval)")
    metrics = json.loads(path.read_text())
    return {k: v for k, v in metrics.items() if k != "per_episode"}
