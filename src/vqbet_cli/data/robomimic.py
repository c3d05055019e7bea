"""robomimic HDF5 files: `data/demo_<n>` groups of actions, rewards, dones and named obs.

Every demo (or the demos a `mask/<filter>` lists) becomes one episode, in the order of
its number. Each observation key is stored under its own name, camera frames as uint8
pixels, and `obs` holds the low-dimensional keys flattened side by side in sorted key
order, as float32. The whole file's layout is checked before anything is written; the
values are then read, checked and written one demo at a time, atomically.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
from vqbet_cli.data.hdf5 import open_hdf5
from vqbet_cli.data.importers import ImportResult, Progress, _check_finite, as_pixels
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.errors import DataError

DEMO_NAME = re.compile(r"demo_(\d+)")
# Store keys the importer writes itself; an observation key of the same name would clash.
RESERVED_KEYS = ("obs", "action", "reward", "done")
# Per-step datasets beside `actions` that become store keys (when every demo has them).
STEP_DATASETS = {"rewards": "reward", "dones": "done"}
KINDS = {"f": "floats", "i": "integers", "u": "unsigned integers", "b": "booleans"}


@dataclass(frozen=True)
class _Demo:
    number: int
    group: Any  # the h5py group data/demo_<number>
    steps: int


@dataclass(frozen=True)
class _Layout:
    """What every selected demo holds, as the first one does."""

    action_width: int
    # obs key -> (step shape, dtype kind): the same in every demo, as the store needs.
    low_dim: dict[str, tuple[tuple[int, ...], str]]
    images: dict[str, tuple[tuple[int, ...], str]]
    step_datasets: tuple[str, ...]  # those of STEP_DATASETS present


def import_robomimic(
    source: Path,
    dest: Path,
    *,
    force: bool = False,
    progress: Progress | None = None,
    filter_key: str | None = None,
) -> ImportResult:
    """A robomimic HDF5 file into an episode store; `filter_key` keeps only the demos
    listed under `mask/<filter_key>` (train, valid, 20_percent, ...). Needs h5py."""
    dest, source = Path(dest), Path(source)
    ensure_writable_target(dest, force)
    h5py, f = open_hdf5(source, "robomimic", "robomimic")
    with f:
        if "data" not in f or not isinstance(f["data"], h5py.Group):
            raise DataError(
                f"{source}: no 'data' group (a robomimic file keeps its demos under "
                "data/demo_<n>); nothing was written"
            )
        demos, skipped = _select(h5py, f, source, filter_key)
        layout = _layout(h5py, demos, source)
        env_name = _env_name(f["data"].attrs.get("env_args"))
        return _write(source, dest, force, progress, filter_key, demos, skipped, layout, env_name)


def _write(
    source: Path,
    dest: Path,
    force: bool,
    progress: Progress | None,
    filter_key: str | None,
    demos: list[_Demo],
    skipped: list[int],
    layout: _Layout,
    env_name: str | None,
) -> ImportResult:
    from vqbet_cli.envs.registry import ENVS  # the registry imports the importers

    low_dim = sorted(layout.low_dim)
    widths = [int(np.prod(layout.low_dim[key][0], dtype=np.int64)) for key in low_dim]
    with atomic_directory(dest, force=force) as tmp:
        out = EpisodeStore.create(
            tmp,
            # robomimic's names (Lift, PickPlaceCan, ...) are not ours: recorded, not claimed.
            env=env_name if env_name in ENVS else None,
            fps=None,
            obs_keys=["obs"],
            action_keys=["action"],
            image_keys=sorted(layout.images),
            attrs={
                "source": {
                    "format": "robomimic",
                    "path": str(source.resolve()),
                    "filter": filter_key,
                    "env_name": env_name,
                    "obs_parts": [
                        {"key": key, "width": width}
                        for key, width in zip(low_dim, widths, strict=True)
                    ],
                    "skipped_empty_demos": skipped,
                }
            },
        )
        for index, demo in enumerate(demos):
            episode = _read_demo(demo, index, layout, source)
            out.append_episode(episode, {"demo_index": np.int64(demo.number)})
            if progress:
                progress(index + 1, len(demos))
        out.close()
        result = ImportResult(dest, out.n_episodes, out.n_steps, out.keys)
    return result


def _select(
    h5py: Any, f: Any, source: Path, filter_key: str | None
) -> tuple[list[_Demo], list[int]]:
    """The demos to import in numeric order (demo_10 after demo_2), and the empty ones left
    out (a store episode needs a step)."""
    data = f["data"]
    numbered = {
        int(m.group(1)): name
        for name in data
        if (m := DEMO_NAME.fullmatch(name)) and isinstance(data[name], h5py.Group)
    }
    if filter_key is not None:
        wanted = _filter_demos(h5py, f, source, filter_key)
        missing = sorted(set(wanted) - set(numbered.values()), key=_demo_order)
        if missing:
            raise DataError(
                f"{source}: mask/{filter_key} lists {missing[0]}, which data/ lacks "
                f"({len(missing)} such); nothing was written"
            )
        numbered = {n: name for n, name in numbered.items() if name in wanted}
    demos, skipped = [], []
    for number in sorted(numbered):
        group = data[numbered[number]]
        where = f"data/{numbered[number]}"
        if "actions" not in group or not isinstance(group["actions"], h5py.Dataset):
            raise DataError(f"{source}: {where} has no 'actions' dataset; nothing was written")
        if "obs" not in group or not isinstance(group["obs"], h5py.Group):
            raise DataError(f"{source}: {where} has no 'obs' group; nothing was written")
        actions = group["actions"]
        steps = actions.shape[0] if actions.ndim else 0
        if steps:
            demos.append(_Demo(number, group, steps))
        else:
            skipped.append(number)
    if not demos:
        chosen = f"mask/{filter_key}" if filter_key is not None else "data/"
        empty = f" ({len(skipped)} empty ones)" if skipped else ""
        raise DataError(
            f"{source}: no demo with steps selected from {chosen}{empty}; nothing was written"
        )
    return demos, skipped


def _filter_demos(h5py: Any, f: Any, source: Path, filter_key: str) -> set[str]:
    if "mask" not in f or not isinstance(f["mask"], h5py.Group):
        raise DataError(
            f"{source}: no 'mask' group, so there are no filter keys to select "
            f"'{filter_key}' from; nothing was written"
        )
    mask = f["mask"]
    if filter_key not in mask or not isinstance(mask[filter_key], h5py.Dataset):
        known = ", ".join(sorted(k for k in mask if isinstance(mask[k], h5py.Dataset)))
        raise DataError(
            f"{source}: no filter key '{filter_key}' (filter keys: {known or 'none'}); "
            "nothing was written"
        )
    names = _read(mask[filter_key], source).reshape(-1)
    return {n.decode() if isinstance(n, bytes) else str(n) for n in names.tolist()}


def _demo_order(name: str) -> tuple[int, str]:
    m = DEMO_NAME.fullmatch(name)
    return (int(m.group(1)) if m else -1, name)


def _layout(h5py: Any, demos: list[_Demo], source: Path) -> _Layout:
    """Check every demo's shapes against the first's, from the metadata alone, so that a
    mismatch in the last demo is refused before the first one is written."""
    first = demos[0]
    reference: _Layout | None = None
    for demo in demos:
        where = f"data/demo_{demo.number}"
        actions = demo.group["actions"]
        _check_numeric(actions, source)
        if actions.ndim != 2:
            raise DataError(
                f"{source}: {where}/actions must be (steps, action dims), has shape "
                f"{actions.shape}; nothing was written"
            )
        step_datasets = tuple(name for name in STEP_DATASETS if name in demo.group)
        for name in step_datasets:
            value = demo.group[name]
            if not isinstance(value, h5py.Dataset):
                raise DataError(f"{source}: {where}/{name} is not a dataset; nothing was written")
            _check_numeric(value, source)
            if value.ndim == 0 or value.shape[0] != demo.steps or value.size != demo.steps:
                raise DataError(
                    f"{source}: {where}/{name} has shape {value.shape} for {demo.steps} "
                    "actions (one number per step); nothing was written"
                )
        obs = demo.group["obs"]
        low_dim: dict[str, tuple[tuple[int, ...], str]] = {}
        images: dict[str, tuple[tuple[int, ...], str]] = {}
        for key in sorted(obs):
            value = obs[key]
            if not isinstance(value, h5py.Dataset):
                raise DataError(
                    f"{source}: {where}/obs/{key} is not a dataset; nothing was written"
                )
            if key in RESERVED_KEYS:
                raise DataError(
                    f"{source}: {where}/obs/{key}: an observation key may not be named "
                    f"{', '.join(RESERVED_KEYS)} (the store's own keys); nothing was written"
                )
            _check_numeric(value, source)
            if value.ndim == 0 or value.shape[0] != demo.steps:
                raise DataError(
                    f"{source}: {where}/obs/{key} has {value.shape[0] if value.ndim else 0} "
                    f"steps, {where}/actions has {demo.steps}; nothing was written"
                )
            # Camera frames are (steps, H, W, C) and all become uint8; anything else is a
            # vector per step, whose kind must agree (the store casts float64 to float32).
            if value.ndim == 4:
                images[key] = (tuple(value.shape[1:]), "pixels")
            else:
                low_dim[key] = (tuple(value.shape[1:]), value.dtype.kind)
        layout = _Layout(actions.shape[1], low_dim, images, step_datasets)
        if reference is None:
            reference = layout
        elif layout != reference:
            raise DataError(
                f"{source}: {where} differs from data/demo_{first.number}: "
                f"{_difference(layout, reference)}; nothing was written"
            )
    assert reference is not None
    if not reference.low_dim and not reference.images:
        raise DataError(
            f"{source}: data/demo_{first.number}/obs holds no observation keys; nothing was written"
        )
    return reference


def _difference(layout: _Layout, reference: _Layout) -> str:
    """How a demo's layout differs from the first demo's, in a few words."""
    parts, ref_parts = (
        {**layout.low_dim, **layout.images},
        {**reference.low_dim, **reference.images},
    )
    if sorted(parts) != sorted(ref_parts):
        return f"obs keys {', '.join(sorted(parts))} against {', '.join(sorted(ref_parts))}"
    for key in sorted(parts):
        if parts[key] != ref_parts[key]:
            (shape, kind), (ref_shape, ref_kind) = parts[key], ref_parts[key]
            return (
                f"obs/{key} holds {KINDS.get(kind, kind)} of step shape {shape}, against "
                f"{KINDS.get(ref_kind, ref_kind)} of {ref_shape}"
            )
    if layout.action_width != reference.action_width:
        return f"actions of {layout.action_width} numbers against {reference.action_width}"
    return (
        f"step datasets {', '.join(layout.step_datasets) or 'none'} against "
        f"{', '.join(reference.step_datasets) or 'none'}"
    )


def _read_demo(demo: _Demo, index: int, layout: _Layout, source: Path) -> dict[str, np.ndarray]:
    """One demo's store arrays, every value checked."""
    where = f"data/demo_{demo.number}"
    raw = {"action": _read(demo.group["actions"], source)}
    names = {"action": f"{where}/actions"}
    for name in layout.step_datasets:
        key = STEP_DATASETS[name]
        raw[key], names[key] = _read(demo.group[name], source).reshape(-1), f"{where}/{name}"
    for key in sorted({**layout.low_dim, **layout.images}):
        raw[key], names[key] = _read(demo.group["obs"][key], source), f"{where}/obs/{key}"
    _check_finite(raw, index, source, names)
    episode = {key: raw[key] for key in layout.low_dim}
    for key in layout.images:
        episode[key] = as_pixels(raw[key], f"{source}: {names[key]}", index)
    vectors = [raw[key].reshape(demo.steps, -1) for key in sorted(layout.low_dim)]
    episode["obs"] = _float32(
        np.concatenate(vectors, axis=1) if vectors else np.zeros((demo.steps, 0)),
        f"{where}/obs",
        source,
    )
    episode["action"] = _float32(raw["action"], names["action"], source)
    if "reward" in raw:
        episode["reward"] = _float32(raw["reward"], names["reward"], source)
    if "done" in raw:
        if not np.isin(raw["done"], (0, 1)).all():
            value = raw["done"][~np.isin(raw["done"], (0, 1))][0].item()
            raise DataError(
                f"{source}: {names['done']} must hold only 0 and 1, holds {value!r} "
                f"(episode {index}); nothing was written"
            )
        episode["done"] = raw["done"].astype(bool)
    return episode


def _float32(value: np.ndarray, where: str, source: Path) -> np.ndarray:
    # Checked once more after the cast: float64 values beyond float32's range become inf.
    with np.errstate(over="ignore"):
        out = value.astype(np.float32)
    if not np.isfinite(out).all():
        raise DataError(
            f"{source}: {where} holds values beyond float32's range; nothing was written"
        )
    return out


def _read(dataset: Any, source: Path) -> np.ndarray:
    try:
        return np.asarray(dataset[()])
    except Exception as exc:  # h5py raises OSError/KeyError for damaged datasets
        raise DataError(f"{source}: cannot read {dataset.name} ({exc})") from exc


def _check_numeric(dataset: Any, source: Path) -> None:
    if dataset.dtype.kind not in "biuf":
        raise DataError(
            f"{source}: {dataset.name.lstrip('/')} must hold numbers, holds {dataset.dtype}; "
            "nothing was written"
        )


def _env_name(env_args: Any) -> str | None:
    """robomimic's environment name from `data.attrs["env_args"]` (a JSON string), if any;
    a missing or unreadable one only loses the name, so it is not an error."""
    if isinstance(env_args, bytes):
        env_args = env_args.decode(errors="replace")
    if not isinstance(env_args, str):
        return None
    try:
        parsed = json.loads(env_args)
    except ValueError:
        return None
    name = parsed.get("env_name") if isinstance(parsed, Mapping) else None
    return name if isinstance(name, str) else None
