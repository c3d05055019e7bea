"""Checkpoints: model, optimiser, sampler and RNG state in safetensors + JSON (no pickle).

A checkpoint folder is written under a temporary name and renamed into place, so a crash
or Ctrl-C never leaves a half-written checkpoint; resuming from one reproduces the run
that was not interrupted.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch

from vqbet_cli.artifacts import atomic_directory, load_tensors, save_tensors
from vqbet_cli.errors import ArtifactError

KEEP = 2
AVERAGED_FILE = "averaged.safetensors"


def _flatten_optimizer(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors, scalars = {}, {}
    for pid, values in state["state"].items():
        for name, value in values.items():
            key = f"{pid}.{name}"
            if torch.is_tensor(value):
                tensors[f"optim.{key}"] = value
            else:
                scalars[key] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict:
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            pid, name = key[len("optim.") :].split(".", 1)
            state.setdefault(int(pid), {})[name] = value
    for key, value in meta["scalars"].items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = value
    return {"state": state, "param_groups": meta["param_groups"]}


def save_checkpoint(
    folder: Path,
    step: int,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    sampler_state: dict[str, torch.Tensor],
    extra: dict[str, Any] | None = None,
    keep: int = KEEP,
    averaged: torch.nn.Module | None = None,
) -> Path:
    """Write `folder/step_XXXXXXX/` atomically and keep only the `keep` newest checkpoints.

    `averaged`: the moving average of the weights, if the run keeps one (AVERAGED_FILE)."""
    target = Path(folder) / f"step_{step:07d}"
    optim_tensors, optim_meta = _flatten_optimizer(optimizer.state_dict())
    with atomic_directory(target, force=True) as tmp:
        save_tensors(tmp / "model.safetensors", model.state_dict())
        if averaged is not None:
            save_tensors(tmp / AVERAGED_FILE, averaged.state_dict())
        save_tensors(
            tmp / "state.safetensors",
            {
                **optim_tensors,
                **{f"sampler.{k}": v for k, v in sampler_state.items()},
                "rng.torch": torch.get_rng_state(),
            },
        )
        (tmp / "state.json").write_text(
            json.dumps({"step": step, "optimizer": optim_meta, **(extra or {})}, indent=1)
        )
    for old in sorted(Path(folder).glob("step_*"))[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return target


def latest_checkpoint(folder: Path) -> Path | None:
    found = sorted(p for p in Path(folder).glob("step_*") if (p / "state.json").exists())
    return found[-1] if found else None


def load_checkpoint(
    path: Path,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    averaged: torch.nn.Module | None = None,
) -> tuple[int, dict[str, torch.Tensor], dict[str, Any]]:
    """Restore model, optimiser, the global RNG and (`averaged`) the weight average;
    return (step, sampler state, extra)."""
    try:
        meta = json.loads((Path(path) / "state.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{path}: unreadable checkpoint ({exc})") from exc
    model.load_state_dict(load_tensors(Path(path) / "model.safetensors"))
    if averaged is not None:
        if not (Path(path) / AVERAGED_FILE).exists():
            raise ArtifactError(
                f"{path}: the checkpoint has no weight average, which this run's config"
                " keeps; resume with the config it was trained with"
            )
        averaged.load_state_dict(load_tensors(Path(path) / AVERAGED_FILE))
    tensors = load_tensors(Path(path) / "state.safetensors")
    optimizer.load_state_dict(_unflatten_optimizer(tensors, meta.pop("optimizer")))
    torch.set_rng_state(tensors["rng.torch"])
    sampler = {k[len("sampler.") :]: v for k, v in tensors.items() if k.startswith("sampler.")}
    return int(meta.pop("step")), sampler, meta
