"""The tokenizer artefact (`tokenizer/`): weights, normaliser, code usage and config."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from vqbet_cli.artifacts.files import (
    atomic_write_text,
    load_tensors,
    read_manifest,
    save_tensors,
    write_manifest,
)
from vqbet_cli.artifacts.runs import TOKENIZER, load_run_config
from vqbet_cli.config import RunConfig, TokenizerConfig, dump_yaml, from_dict, load_yaml, to_dict
from vqbet_cli.data.demonstrations import (
    Demonstrations,
    load_demonstrations,
    tokenizer_chunks,
    tokenizer_split,
)
from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.models.tokenizer import ActionTokenizer

# tokenizer/code_usage.safetensors: how often each code combination occurs in the data.
CODE_USAGE = "code_usage.safetensors"


def finished_tokenizer_metrics(
    folder: Path, cfg: RunConfig, demos: Demonstrations
) -> dict[str, Any] | None:
    """The metrics of a tokenizer artefact that already holds what `cfg` asks for (same
    config, same data, every step trained), or None when it must be (re)trained."""
    try:
        manifest = read_manifest(folder, "tokenizer")
        spec = load_yaml(folder / "config.yaml")
        metrics = json.loads((folder / "metrics.json").read_text())
    except (ArtifactError, UsageError, OSError, ValueError):
        return None
    same = (
        spec.get("tokenizer") == to_dict(cfg.tokenizer)
        and manifest.get("data_fingerprint") == demos.fingerprint
        and metrics.get("training", {}).get("steps", -1) >= cfg.tokenizer.steps
    )
    return metrics if same else None


def code_usage_from_data(tok: ActionTokenizer, cfg: RunConfig) -> torch.Tensor:
    """Code-combination counts of a tokenizer over its run's training chunks, for a
    tokenizer artefact made before they were recorded."""
    demos = load_demonstrations(cfg.data)
    chunks = tokenizer_chunks(demos, tokenizer_split(demos, cfg)[0], tok.cfg.chunk)
    tok.eval()
    return tok.count_combinations(tok.encode(torch.from_numpy(chunks).to(torch.float32)))


def ensure_code_usage(model: torch.nn.Module, root: Path) -> None:
    """Give a VQ-BeT policy's tokenizer its code-combination counts where its artefact
    predates them, counted from the data it was trained on, when that data is here and
    still the same (its fingerprint). Otherwise leave it: masking then refuses clearly."""
    from vqbet_cli.data.store import EpisodeStore

    tok = getattr(model, "tokenizer", None)
    if tok is None or tok.combo_counts is not None:
        return
    manifest = read_manifest(Path(root) / TOKENIZER, "tokenizer", verify=False)
    data = manifest.get("data")
    if not data or not Path(data).exists():
        return
    if EpisodeStore.open(data).fingerprint() != manifest.get("data_fingerprint"):
        return
    tok.combo_counts = code_usage_from_data(tok, load_run_config(root))


def save_tokenizer(
    folder: Path, tok: ActionTokenizer, metrics: dict[str, Any], demos: Demonstrations
) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    state = tok.state_dict()
    save_tensors(
        folder / "weights.safetensors",
        {k: v for k, v in state.items() if not k.startswith("normalizer.")},
    )
    save_tensors(
        folder / "normalizer.safetensors",
        {k[len("normalizer.") :]: v for k, v in state.items() if k.startswith("normalizer.")},
    )
    if tok.combo_counts is not None:
        save_tensors(folder / CODE_USAGE, {"combo_counts": tok.combo_counts})
    atomic_write_text(
        folder / "config.yaml",
        dump_yaml({"tokenizer": to_dict(tok.cfg), "action_dim": tok.action_dim}),
    )
    atomic_write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_manifest(folder, "tokenizer", {"data": demos.path, "data_fingerprint": demos.fingerprint})


def load_tokenizer(folder: Path) -> tuple[ActionTokenizer, dict[str, Any]]:
    """A tokenizer artefact, verified against its manifest."""
    manifest = read_manifest(folder, "tokenizer")
    spec = load_yaml(Path(folder) / "config.yaml")
    tok = ActionTokenizer(from_dict(TokenizerConfig, spec["tokenizer"]), int(spec["action_dim"]))
    state = load_tensors(Path(folder) / "weights.safetensors")
    state.update(
        {
            f"normalizer.{k}": v
            for k, v in load_tensors(Path(folder) / "normalizer.safetensors").items()
        }
    )
    try:
        tok.load_state_dict(state)
    except RuntimeError as exc:
        raise ArtifactError(f"{folder}: weights do not fit its config ({exc})") from exc
    if (Path(folder) / CODE_USAGE).exists():  # older tokenizers lack it
        counts = load_tensors(Path(folder) / CODE_USAGE).get("combo_counts")
        if counts is None or counts.shape != (tok.cfg.codebook_size**tok.cfg.layers,):
            raise ArtifactError(f"{folder}/{CODE_USAGE}: does not fit the tokenizer's codebooks")
        tok.combo_counts = counts
    tok.eval()
    return tok, manifest


# ----- stage 2: the policy ------------------------------------------------------------------
def run_tokenizer(run: Path) -> tuple[ActionTokenizer, dict[str, Any]]:
    """The run's tokenizer, refused unless its hash is the one the run recorded."""
    folder = Path(run) / TOKENIZER
    if not (folder / "manifest.json").exists():
        raise ArtifactError(
            f"{run}: the run has no tokenizer; train it first "
            "(`vqbet train --stage vq` or `vqbet tokenize`)"
        )
    tok, manifest = load_tokenizer(folder)
    recorded = read_manifest(run, "run", verify=False).get("tokenizer_hash")
    if recorded != manifest["content_hash"]:
        raise ArtifactError(
            f"{folder}: its hash {manifest['content_hash'][:12]} is not the one "
            f"the run recorded ({str(recorded)[:12]}); retrain the tokenizer"
        )
    return tok, manifest
