"""Importers: foreign datasets into the episode store, written atomically.

Each importer reads its source completely, checks every value, and writes into a
temporary folder that becomes the destination only when everything succeeded.
"""

from __future__ import annotations

import importlib
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
from vqbet_cli.data.adapters import ImportAdapter
from vqbet_cli.data.store import EpisodeStore, iter_episodes
from vqbet_cli.errors import DataError

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class ImportResult:
    path: Path
    episodes: int
    steps: int
    keys: list[str]


def _check_finite(
    episode: dict[str, np.ndarray],
    index: int,
    source: Path,
    where: Mapping[str, str] | None = None,
) -> None:
    """Refuse non-finite values; `where` names the source array of a key (else data/<key>)."""
    for key, value in episode.items():
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            step = int(np.flatnonzero(~np.isfinite(value.reshape(len(value), -1)).all(axis=1))[0])
            name = (where or {}).get(key, f"data/{key}")
            raise DataError(
                f"{source}: {name} holds NaN or inf in episode {index} at step {step}; "
                "nothing was written"
            )


def as_pixels(values: np.ndarray, where: str, index: int) -> np.ndarray:
    """Camera frames (steps, H, W, 1 or 3) as the uint8 pixels an image key holds.

    Float frames of whole numbers in 0..255 (Diffusion Policy's buffers) convert losslessly;
    anything else is refused, since rescaling it would be a guess about its meaning."""
    if values.ndim != 4 or values.shape[-1] not in (1, 3):
        raise DataError(
            f"{where}: camera frames must be (steps, height, width, 1 or 3), "
            f"episode {index} has {values.shape}; nothing was written"
        )
    if values.dtype == np.uint8:
        return values
    if values.dtype.kind in "iuf" and values.size:
        low, high = values.min(), values.max()
        if low >= 0 and high <= 255 and np.array_equal(values, np.round(values)):
            return values.astype(np.uint8)
    raise DataError(
        f"{where}: camera frames must be 8-bit pixels (whole numbers 0..255), episode "
        f"{index} holds {values.dtype} values outside them; nothing was written"
    )


def import_diffusion_policy(
    source: Path,
    dest: Path,
    *,
    force: bool = False,
    progress: Progress | None = None,
    adapters: Sequence[ImportAdapter] = (),
) -> ImportResult:
    """A Diffusion-Policy replay buffer. A buffer that one of `adapters` recognises (the
    registered environments' own, through `vqbet data import`) also gets that
    environment's `obs` key, its name and its control rate."""
    dest = Path(dest)
    ensure_writable_target(dest, force)
    src = EpisodeStore.open(source)
    adapter = next((a for a in adapters if a.recognises(src)), None)
    keys = src.keys
    image_keys = [k for k in keys if src.array(k).ndim == 4 and src.array(k).shape[-1] in (1, 3)]
    obs_keys = ["obs"] if adapter is not None or "obs" in keys else []
    with atomic_directory(dest, force=force) as tmp:
        out = EpisodeStore.create(
            tmp,
            env=adapter.env if adapter is not None else src.attrs.get("env"),
            fps=adapter.fps if adapter is not None else src.attrs.get("fps"),
            obs_keys=obs_keys,
            action_keys=["action"] if "action" in keys else [],
            image_keys=image_keys,
            attrs={"source": {"format": "diffusion-policy", "path": str(Path(source).resolve())}},
        )
        for index, episode in enumerate(iter_episodes(src, keys)):
            _check_finite(episode, index, Path(source))
            for key in image_keys:
                episode[key] = as_pixels(episode[key], f"{source}: data/{key}", index)
            if adapter is not None:
                parts = dict(adapter.parts(episode)) if adapter.parts is not None else {}
                episode = {"obs": adapter.observation(episode), **parts, **episode}
            out.append_episode(episode)
            if progress:
                progress(index + 1, src.n_episodes)
        out.close()
        result = ImportResult(dest, out.n_episodes, out.n_steps, out.keys)
    return result


def _role_keys(names: Sequence[str], prefixes: Sequence[str]) -> list[str]:
    return [n for n in names if any(n == p or n.startswith(p + "_") for p in prefixes)]


def import_npz(
    source: Path,
    dest: Path,
    *,
    force: bool = False,
    env: str | None = None,
    fps: float | None = None,
    progress: Progress | None = None,
) -> ImportResult:
    """An .npz of time-major arrays plus `episode_ends` (cumulative) or `episode_lengths`.

    Roles follow the names: obs*/observation* are observations, action* actions, goal*
    goals, img*/image* images.
    """
    dest, source = Path(dest), Path(source)
    ensure_writable_target(dest, force)
    if not source.is_file():
        raise DataError(f"{source}: no such file")
    # Anything but a zip would reach numpy's .npy or pickle readers, whose errors mislead.
    if not zipfile.is_zipfile(source):
        raise DataError(
            f"{source}: not an .npz archive (a zip of .npy arrays, as numpy.savez writes)"
        )
    try:
        with np.load(source, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except Exception as exc:  # zipfile/ValueError/OSError for damaged or pickled files
        raise DataError(f"{source}: cannot read as .npz ({exc})") from exc
    if "episode_ends" in arrays:
        ends = arrays.pop("episode_ends").astype(np.int64).reshape(-1)
    elif "episode_lengths" in arrays:
        ends = np.cumsum(arrays.pop("episode_lengths").astype(np.int64).reshape(-1))
    else:
        raise DataError(f"{source}: needs an 'episode_ends' or 'episode_lengths' array")
    if not arrays:
        raise DataError(f"{source}: holds no data arrays")
    if len(ends) == 0 or ends[0] <= 0 or np.any(np.diff(ends) <= 0):
        raise DataError(f"{source}: episode_ends must be positive and strictly increasing")
    for name, value in arrays.items():
        if value.ndim == 0 or value.shape[0] != ends[-1]:
            raise DataError(
                f"{source}: '{name}' has {value.shape[:1]} steps, episodes end at {ends[-1]}"
            )
    names = sorted(arrays)
    image_keys = _role_keys(names, ("img", "image", "images", "rgb"))
    with atomic_directory(dest, force=force) as tmp:
        out = EpisodeStore.create(
            tmp,
            env=env,
            fps=fps,
            obs_keys=_role_keys(names, ("obs", "observation", "observations", "state")),
            action_keys=_role_keys(names, ("action", "actions")),
            goal_keys=_role_keys(names, ("goal", "goals")),
            image_keys=image_keys,
            attrs={"source": {"format": "npz", "path": str(source.resolve())}},
        )
        start = 0
        for index, end in enumerate(ends):
            episode = {name: arrays[name][start:end] for name in names}
            _check_finite(episode, index, source)
            for key in image_keys:
                episode[key] = as_pixels(episode[key], f"{source}: '{key}'", index)
            out.append_episode(episode)
            start = int(end)
            if progress:
                progress(index + 1, len(ends))
        out.close()
        result = ImportResult(dest, out.n_episodes, out.n_steps, out.keys)
    return result


def _deferred(module: str, name: str) -> Callable[..., ImportResult]:
    """An importer whose module is imported on first use: the robomimic and LeRobot
    importers build on this module, and their libraries (h5py, pyarrow, PyAV) are extras."""

    def run(source: Path, dest: Path, **options: Any) -> ImportResult:
        return getattr(importlib.import_module(module), name)(source, dest, **options)

    run.__name__ = name
    return run


IMPORTERS: dict[str, Callable[..., ImportResult]] = {
    "diffusion-policy": import_diffusion_policy,
    "npz": import_npz,
    "robomimic": _deferred("vqbet_cli.data.robomimic", "import_robomimic"),
    "lerobot": _deferred("vqbet_cli.data.lerobot_import", "import_lerobot"),
    "gpt-driver": _deferred("vqbet_cli.data.gpt_driver", "import_gpt_driver"),
}
