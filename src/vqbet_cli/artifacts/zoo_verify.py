"""Checking the zoo's shipped models against their manifests (`vqbet zoo verify`).

Each artefact folder of a model (tokenizer/, policy/, and any other holding a manifest or
weights, its packed data side data_side/ among them) is checked file by file against its
manifest.json; the card must name the shipped hashes, the policy its tokenizer, each
evaluation the shipped policy, and the data side the policy's training data.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

CARD = "card.json"  # zoo_export.CARD, named here so that importing this needs no torch
# Every model holds these artefact folders; any other folder of it holding a manifest or
# weights (a best checkpoint, say) is an artefact folder too.
REQUIRED_ARTEFACTS = ("tokenizer", "policy")
EVAL = "eval"
# evaluate/packed_data.py's folder, manifest kind and outcomes file, named here for the same
# reason.
DATA_SIDE, DATA_SIDE_KIND, DATA_SIDE_OUTCOMES = "data_side", "data-side", "outcomes.json"


@dataclass
class FolderCheck:
    """One part of a zoo model, how many files it holds and what is wrong with it."""

    folder: str
    files: int
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def model_folders() -> dict[str, Path]:
    """Every folder of the zoo that looks like a model (a policy or a card), by name."""
    from vqbet_cli.artifacts.zoo import zoo_root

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
    _check_data_side(model, artefacts, _read_json_or_none(model / CARD))
    checks = [check for _, check in artefacts.values()]
    checks.append(_check_card(model, hashes))
    if (model / EVAL).is_dir():
        checks.append(_check_evaluations(model / EVAL, hashes.get("policy")))
    return checks


def _artefact_folders(model: Path) -> list[str]:
    """The required artefact folders, then every other folder holding a manifest or weights."""
    from vqbet_cli.artifacts.files import MANIFEST

    found = [
        folder.relative_to(model).as_posix()
        for folder in sorted(model.rglob("*"))
        if folder.is_dir()
        and not any(part.startswith(".") for part in folder.relative_to(model).parts)
        and ((folder / MANIFEST).is_file() or any(folder.glob("*.safetensors")))
    ]
    return [*REQUIRED_ARTEFACTS, *(name for name in found if name not in REQUIRED_ARTEFACTS)]


def _check_artefact(model: Path, name: str) -> tuple[dict | None, FolderCheck]:
    from vqbet_cli.artifacts.files import manifest_problems

    folder = model / name
    if not folder.is_dir():
        return None, FolderCheck(name, 0, [f"{name}/ is missing"])
    kind = name if name in REQUIRED_ARTEFACTS else DATA_SIDE_KIND if name == DATA_SIDE else None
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


def _check_data_side(
    model: Path, artefacts: dict[str, tuple[dict | None, FolderCheck]], card: dict | None
) -> None:
    """A packed data side must be of the policy's training data and its environment (an
    evaluation uses it only then), as its outcomes file says."""
    manifest, side_check = artefacts.get(DATA_SIDE, (None, None))
    policy, _ = artefacts["policy"]
    if manifest is None or side_check is None:
        return
    side = _read_json_or_none(model / DATA_SIDE / DATA_SIDE_OUTCOMES)
    if side is None:
        side_check.problems.append(f"{DATA_SIDE_OUTCOMES} is missing or not valid JSON")
        return
    trained_on = (policy or {}).get("data_fingerprint")
    packed = side.get("fingerprint")
    if trained_on and packed != trained_on:
        side_check.problems.append(
            f"packed from data {str(packed)[:12]}, not the policy's training data "
            f"({trained_on[:12]})"
        )
    env = (card or {}).get("env")
    if env and side.get("env") != env:
        side_check.problems.append(f"packed for {side.get('env')}, not the model's {env}")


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
