"""A model's training data's side, packed beside it: compared with where the data is not.

`vqbet eval` puts the policy's outcome distribution beside its training data's
(`datasets.read_data_side`); a zoo model travels without its data, so `vqbet zoo add` (and
`vqbet zoo add-data-side` for models packed before) writes what that comparison reads into
the model's `data_side/` folder:

- `outcomes.json`: the environment whose labels these are, the store's path (as training
  recorded it) and fingerprint, every episode's outcome label, and each drawn episode's;
- `trajectories.safetensors`: the drawn episodes (`datasets.PLOTTED_EPISODES`), each
  decimated to at most MAX_POINTS steps (first and last kept), holding only what the
  environment's plot scene draws: each episode's first observation in full (`first`:
  PushT's block outline, BlockPush's targets) and, for every kept step, only the columns
  its paths are drawn from (`path`, the episodes one after another, `lengths` long; see
  `path_columns`). The other columns come back as the first observation's values, which
  the scene does not read. `source_lengths`: each episode's steps before decimation;
- `manifest.json`: the sha256 of both, so `vqbet zoo verify` checks them as it does the
  model's other artefacts, and loading refuses a changed file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.errors import ArtifactError

DATA_SIDE = "data_side"  # the folder of a model (beside tokenizer/ and policy/)
KIND = "data-side"  # its manifest's kind
OUTCOMES_FILE = "outcomes.json"
TRAJECTORIES_FILE = "trajectories.safetensors"
SCHEMA = 1
MAX_POINTS = 200  # steps kept of each drawn episode: a line plot needs no more


@dataclass(frozen=True)
class PackedInfo:
    """What a packed data side says of itself (outcomes.json without the labels)."""

    folder: Path
    env: str
    data: str | None  # the store's path as training recorded it
    fingerprint: str
    episodes: int


def path_columns(env_name: str, obs_dim: int) -> list[int]:
    """The observation columns the environment's plot scene draws paths from (every step,
    `PlotScene.path_columns`); of the first step it may read every column. A scene that does
    not say keeps them all."""
    from vqbet_cli.envs.registry import get_spec

    scene = get_spec(env_name).scene
    if scene is None:  # plots._draw_generic: obs[0], obs[1] (or obs[0] over time)
        return list(range(min(2, obs_dim)))
    drawn = scene.path_columns
    if drawn is None or max(drawn) >= obs_dim:
        return list(range(obs_dim))
    return list(drawn)


def decimated(length: int, points: int = MAX_POINTS) -> np.ndarray:
    """At most `points` step indices spread evenly over `length` steps, first and last kept."""
    if length <= points:
        return np.arange(length)
    return np.unique(np.linspace(0, length - 1, points).round().astype(np.int64))


def pack_data_side(side: Any, env_name: str, recorded: str | None, dest: Path) -> None:
    """Write `side` (a `datasets.DataSide` read for `env_name`) into the folder `dest`
    (outcomes.json, trajectories.safetensors, manifest.json); `recorded`: the store's path
    as training recorded it. `dest` is written as it is: make it a temporary folder."""
    from safetensors.numpy import save

    from vqbet_cli.artifacts.files import atomic_write_bytes, atomic_write_text, write_manifest

    trajectories = [np.asarray(t.obs, dtype=np.float32) for t in side.trajectories]
    trajectories = [t.reshape(len(t), -1) for t in trajectories]
    obs_dim = trajectories[0].shape[1] if trajectories else 0
    columns = path_columns(env_name, obs_dim) if obs_dim else []
    kept = [t[decimated(len(t))] for t in trajectories]
    width = len(columns)
    tensors = {
        "first": np.stack([t[0] for t in kept]) if kept else np.zeros((0, 0), np.float32),
        "path": (
            np.concatenate([t[:, columns] for t in kept])
            if kept
            else np.zeros((0, width), np.float32)
        ),
        "lengths": np.array([len(t) for t in kept], dtype=np.int64),
        "source_lengths": np.array([len(t) for t in trajectories], dtype=np.int64),
    }
    outcomes = {
        "schema": SCHEMA,
        "env": env_name,
        "data": recorded,
        "fingerprint": side.fingerprint,
        "episodes": len(side.labels),
        "labels": list(side.labels),
        "plotted": {
            "labels": [t.outcome for t in side.trajectories],  # each drawn episode's
            "obs_dim": obs_dim,
            "columns": columns,
            "max_points": MAX_POINTS,
        },
    }
    dest = Path(dest)
    atomic_write_text(dest / OUTCOMES_FILE, json.dumps(outcomes, indent=1) + "\n")
    # safetensors writes an array's memory as it lies: C order, or its rows come out mixed.
    contiguous = {name: np.ascontiguousarray(value) for name, value in tensors.items()}
    atomic_write_bytes(dest / TRAJECTORIES_FILE, save(contiguous))
    write_manifest(dest, KIND, {"env": env_name, "fingerprint": side.fingerprint})


def write_data_side(
    model: Path,
    store: Path,
    env_name: str,
    recorded: str | None,
    fingerprint: str | None,
    force: bool = False,
) -> Any:
    """Read `store`'s data side for `env_name` and write it into `model/data_side/`,
    atomically (a previous one is replaced only with `force`, once the new one is whole);
    return it. `fingerprint`: the model's training data's, which the store's must be (a
    DataError before anything is written, if not); `recorded`: that data's path as
    training recorded it."""
    from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
    from vqbet_cli.errors import DataError
    from vqbet_cli.evaluate.datasets import read_data_side

    folder = Path(model) / DATA_SIDE
    ensure_writable_target(folder, force)
    if not fingerprint:
        raise DataError(f"{model}: records no training data fingerprint to check {store} against")
    side = read_data_side(Path(store), env_name)
    if side.fingerprint != fingerprint:
        raise DataError(
            f"{store} is not the data the model was trained on (fingerprint "
            f"{side.fingerprint[:12]}, the model's {fingerprint[:12]})"
        )
    with atomic_directory(folder, force=force) as tmp:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp's folder is private; a model's is not
        pack_data_side(side, env_name, recorded, tmp)
    return side


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def packed_fingerprint(folder: Path) -> str | None:
    """The fingerprint a data_side/ folder says it was packed from (unverified); None when
    it says none."""
    try:
        return json.loads((Path(folder) / OUTCOMES_FILE).read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        return None


def read_packed_data_side(folder: Path) -> tuple[PackedInfo, Any]:
    """What the packed data side in `folder` says of itself, and it as a
    `datasets.DataSide` (its path: `folder`); every file is checked against the manifest
    first, so a changed one is an ArtifactError."""
    from safetensors.numpy import load

    from vqbet_cli.artifacts.files import naming, read_json, read_manifest
    from vqbet_cli.evaluate.datasets import DataSide
    from vqbet_cli.evaluate.plots import Trajectory

    folder = Path(folder)
    read_manifest(folder, KIND)
    outcomes = read_json(folder / OUTCOMES_FILE, "corrupt data side")
    required = ("env", "fingerprint", "episodes", "labels", "plotted")
    if not isinstance(outcomes, dict) or any(key not in outcomes for key in required):
        raise ArtifactError(f"{folder / OUTCOMES_FILE}: not a packed data side")
    if outcomes.get("schema", 0) > SCHEMA:
        raise ArtifactError(f"{folder}: made by a newer vqbet (schema {outcomes['schema']})")
    with naming(folder / TRAJECTORIES_FILE):
        raw = (folder / TRAJECTORIES_FILE).read_bytes()
    try:
        tensors = load(raw)
        first, path, lengths = tensors["first"], tensors["path"], tensors["lengths"]
    except Exception as exc:  # safetensors raises its own error type for damaged files
        raise ArtifactError(
            f"{folder / TRAJECTORIES_FILE}: not a packed data side ({exc})"
        ) from exc
    labels, plotted = outcomes["labels"], outcomes["plotted"]
    drawn, columns = plotted["labels"], plotted["columns"]
    if not (len(drawn) == len(first) == len(lengths) and int(lengths.sum()) == len(path)):
        raise ArtifactError(f"{folder}: its trajectories do not match {OUTCOMES_FILE}")
    trajectories = []
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    for k, label in enumerate(drawn):
        rows = path[offsets[k] : offsets[k + 1]]
        obs = np.repeat(first[k][None, :], len(rows), axis=0)
        obs[:, columns] = rows
        trajectories.append(Trajectory(obs, label))
    info = PackedInfo(
        folder, outcomes["env"], outcomes.get("data"), outcomes["fingerprint"], len(labels)
    )
    return info, DataSide(str(folder), outcomes["fingerprint"], labels, trajectories)


def packed_side_for(
    folder: Path, info: dict[str, Any], env: str, tell: Callable[[str], None], why: str = ""
) -> Any:
    """The data side packed in `folder` with the policy `info` describes (load_policy's
    info), for an evaluation in `env`, with a one-line note to `tell`; None (the note says
    why) when it is unfit to compare with: packed for another environment, or of other data
    than the policy was trained on. `why`: what the note first says of the recorded data
    (it is not here, it changed)."""
    packed, side = read_packed_data_side(folder)
    unfit = None
    if packed.env != env:
        unfit = f"are of {packed.env}, not {env}"
    elif info.get("data_fingerprint") and packed.fingerprint != info["data_fingerprint"]:
        unfit = "are of other data than the policy was trained on"
    if unfit is not None:
        tell(
            f"note: {why}the outcomes packed with the model {unfit};"
            " pass --data to compare outcomes with a store"
        )
        return None
    tell(
        f"note: {why}comparing with the outcome distribution packed with the model"
        f" ({packed.episodes} episodes of {packed.data or 'its training data'})"
    )
    return side


def packed_folder(info: dict[str, Any]) -> Path | None:
    """The data_side/ folder of the policy folder `info` was loaded from (load_policy's
    info["path"]), if it has one; a checkpoint of a run (`RUN@stepN`) has none."""
    where = info.get("path")
    if not where:
        return None
    folder = Path(str(where)) / DATA_SIDE
    return folder if folder.is_dir() else None
