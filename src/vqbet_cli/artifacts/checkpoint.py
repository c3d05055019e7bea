"""Checkpoints: model, optimiser, sampler and RNG state in safetensors + JSON (no pickle).

A checkpoint folder is written under a temporary name and renamed into place, and an old
one is renamed away before it is deleted, so a crash, Ctrl-C or SIGKILL never leaves a
half-written `step_*` folder; resuming from one reproduces the run that was not
interrupted. What a kill can leave (hidden temporary folders, a replaced checkpoint's
backup) is tidied by `recover_checkpoints` when training starts again.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import torch

from vqbet_cli.artifacts.files import atomic_directory, load_tensors, save_tensors
from vqbet_cli.errors import ArtifactError

KEEP = 2
AVERAGED_FILE = "averaged.safetensors"
# What every checkpoint holds (AVERAGED_FILE too, for a run that keeps an average).
CHECKPOINT_FILES = ("model.safetensors", "state.safetensors", "state.json")
# A checkpoint being pruned is renamed to this first, so no `step_*` is ever half-deleted.
PRUNING_SUFFIX = ".pruning"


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


def rank_state(
    sampler_state: dict[str, torch.Tensor], generators: dict[str, torch.Generator] | None
) -> dict[str, torch.Tensor]:
    """What differs between the processes of a training: where its sampler stands and
    its random number generators (torch's global one and the stage's own)."""
    return {
        **{f"sampler.{k}": v for k, v in sampler_state.items()},
        "rng.torch": torch.get_rng_state(),
        **{f"rng.{name}": g.get_state() for name, g in (generators or {}).items()},
    }


def save_checkpoint(
    folder: Path,
    step: int,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    sampler_state: dict[str, torch.Tensor],
    extra: dict[str, Any] | None = None,
    keep: int = KEEP,
    averaged: torch.nn.Module | None = None,
    generators: dict[str, torch.Generator] | None = None,
    other_ranks: list[dict[str, torch.Tensor]] | None = None,
) -> Path:
    """Write `folder/step_XXXXXXX/` atomically and keep only the `keep` newest checkpoints.

    `averaged`: the moving average of the weights, if the run keeps one (AVERAGED_FILE).
    `generators`: random number generators of the stage besides torch's global one (the
    tokenizer's codebook re-seeding), saved so that a resumed run draws what it would have.
    `other_ranks`: the `rank_state` of processes 1.. of a distributed training, kept under
    `rank<r>.` so that each resumes its own shard."""
    target = Path(folder) / f"step_{step:07d}"
    optim_tensors, optim_meta = _flatten_optimizer(optimizer.state_dict())
    ranks = [rank_state(sampler_state, generators), *(other_ranks or [])]
    per_rank = {
        (key if rank == 0 else f"rank{rank}.{key}"): value
        for rank, state in enumerate(ranks)
        for key, value in state.items()
    }
    meta = {"step": step, "optimizer": optim_meta, **(extra or {})}
    if len(ranks) > 1:
        meta["processes"] = len(ranks)
    with atomic_directory(target, force=True) as tmp:
        save_tensors(tmp / "model.safetensors", model.state_dict())
        if averaged is not None:
            save_tensors(tmp / AVERAGED_FILE, averaged.state_dict())
        save_tensors(tmp / "state.safetensors", {**optim_tensors, **per_rank})
        (tmp / "state.json").write_text(json.dumps(meta, indent=1))
    for old in sorted(Path(folder).glob("step_*"))[:-keep]:
        remove_checkpoint(old)
    return target


def remove_checkpoint(path: Path) -> None:
    """Delete a checkpoint folder: renamed away first, so a kill midway leaves no `step_*`
    with some of its files gone, only a hidden folder that the next start removes."""
    doomed = path.with_name(f".{path.name}{PRUNING_SUFFIX}")
    shutil.rmtree(doomed, ignore_errors=True)
    os.replace(path, doomed)
    shutil.rmtree(doomed, ignore_errors=True)


def is_complete(path: Path) -> bool:
    return all((Path(path) / name).is_file() for name in CHECKPOINT_FILES)


def latest_checkpoint(folder: Path) -> Path | None:
    """The newest complete checkpoint in `folder`, or None."""
    found = sorted(p for p in Path(folder).glob("step_*") if p.is_dir() and is_complete(p))
    return found[-1] if found else None


def recover_checkpoints(folder: Path) -> None:
    """Tidy what a killed training left in a checkpoint folder (the caller is its only
    writer): a checkpoint whose replacement was cut off between its two renames comes back
    from its backup; temporary and half-pruned folders go, as does a `step_*` folder
    missing files (pruned midway by a version that deleted in place)."""
    from vqbet_cli.artifacts.runs import recover_interrupted_writes

    folder = Path(folder)
    if not folder.is_dir():
        return
    recover_interrupted_writes(folder)
    for entry in folder.iterdir():
        if entry.name.startswith(".") and entry.name.endswith(PRUNING_SUFFIX):
            shutil.rmtree(entry, ignore_errors=True)
        elif entry.name.startswith("step_") and entry.is_dir() and not is_complete(entry):
            remove_checkpoint(entry)


def load_checkpoint(
    path: Path,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    averaged: torch.nn.Module | None = None,
    generators: dict[str, torch.Generator] | None = None,
    rank: int = 0,
    processes: int = 1,
) -> tuple[int, dict[str, torch.Tensor], dict[str, Any]]:
    """Restore model, optimiser, the global RNG, (`averaged`) the weight average and the
    stage's own `generators` (those the checkpoint holds); return (step, sampler state,
    extra). `rank` of `processes`: which process of a distributed training resumes (the
    checkpoint must have been written by as many)."""
    try:
        meta = json.loads((Path(path) / "state.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{path}: unreadable checkpoint ({exc})") from exc
    written_by = int(meta.pop("processes", 1))
    if written_by != processes:
        raise ArtifactError(
            f"{path}: written by a training on {written_by} process(es); resume it with"
            f" --nproc {written_by}, not {processes}"
        )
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
    if rank:  # this process's own sampler and generators
        prefix = f"rank{rank}."
        tensors = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
    torch.set_rng_state(tensors["rng.torch"])
    for name, generator in (generators or {}).items():
        if f"rng.{name}" in tensors:  # checkpoints made before it was saved lack it
            generator.set_state(tensors[f"rng.{name}"])
    sampler = {k[len("sampler.") :]: v for k, v in tensors.items() if k.startswith("sampler.")}
    return int(meta.pop("step")), sampler, meta
