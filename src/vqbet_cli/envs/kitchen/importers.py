"""Franka Kitchen importers: BeT's relay-kitchen arrays, and D4RL or Minari HDF5 files.

Every importer writes the 30-number state the policies use as `obs` (robot joint
positions 9, then object positions 21) and the 9-number joint-velocity command as
`action`, at the kitchen's 12.5 Hz (dt 0.08 s). Each reads and checks its source
completely before anything is written, and writes atomically.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
from vqbet_cli.data.hdf5 import open_hdf5
from vqbet_cli.data.importers import ImportResult, Progress, _check_finite
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.errors import DataError

KITCHEN_ENV = "kitchen"
KITCHEN_FPS = 12.5
STATE_DIM = 30
ACTION_DIM = 9
BET_FILES = ("observations_seq.npy", "actions_seq.npy", "existence_mask.npy")
LAYOUTS = ("auto", "time-major", "episode-major")
MINARI_EPISODE = re.compile(r"episode_(\d+)")


def kitchen_state(obs: np.ndarray) -> np.ndarray:
    """The 30-number state from a kitchen observation of 30, 59 or 60 numbers.

    D4RL and relay-kitchen observations (60: state 30, then goal 30) start with the state;
    gymnasium-robotics' 59 are robot positions 9, velocities 9, object positions 21 and
    velocities 20, so the state is obs[0:9] followed by obs[18:39].
    """
    if obs.shape[-1] == 59:
        return np.concatenate([obs[..., 0:9], obs[..., 18:39]], axis=-1).astype(np.float32)
    return np.asarray(obs[..., :STATE_DIM], dtype=np.float32)


def _check_obs_width(width: int, where: str) -> None:
    if width not in (30, 59, 60):
        raise DataError(
            f"{where} has {width} numbers per step; a kitchen observation has 30, 59 "
            "(gymnasium-robotics) or 60 (D4RL, relay-kitchen)"
        )


def _check_numeric(dtype: np.dtype, where: str) -> None:
    if dtype.kind not in "fiub":
        raise DataError(f"{where} must hold numbers, holds {dtype}")


def _write_kitchen(
    dest: Path,
    force: bool,
    source: Path,
    episodes: Iterable[tuple[int, dict[str, np.ndarray]]],
    total: int,
    where: Mapping[str, str],
    source_attrs: dict[str, Any],
    progress: Progress | None,
) -> ImportResult:
    """Write `total` (source episode number, episode) pairs; an error removes them all."""
    with atomic_directory(dest, force=force) as tmp:
        out = EpisodeStore.create(
            tmp,
            env=KITCHEN_ENV,
            fps=KITCHEN_FPS,
            obs_keys=["obs"],
            action_keys=["action"],
            attrs={"source": source_attrs},
        )
        for done, (index, episode) in enumerate(episodes, start=1):
            _check_finite(episode, index, source, where)
            out.append_episode(episode)
            if progress:
                progress(done, total)
        out.close()
        result = ImportResult(dest, out.n_episodes, out.n_steps, out.keys)
    return result


# ----- BeT's relay-kitchen arrays ---------------------------------------------------------


def _load_npy(folder: Path, name: str) -> np.ndarray:
    path = folder / name
    if not path.is_file():
        raise DataError(f"{folder}: no {name} (a bet-kitchen folder holds {', '.join(BET_FILES)})")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:  # ValueError/OSError for damaged or pickled files
        raise DataError(f"{path}: cannot read as .npy ({exc})") from exc


def _prefix_gap(mask: np.ndarray) -> tuple[int, int, int] | None:
    """The first episode (row) whose steps are not a prefix of ones: (episode, missing, later)."""
    lengths = mask.sum(axis=1)
    prefix = np.arange(mask.shape[1])[None, :] < lengths[:, None]
    bad = np.flatnonzero((mask != prefix).any(axis=1))
    if not len(bad):
        return None
    row = mask[bad[0]]
    missing = int(np.argmin(row))
    later = missing + int(np.argmax(row[missing:]))
    return int(bad[0]), missing, later


def _describe_gap(gap: tuple[int, int, int]) -> str:
    episode, missing, later = gap
    return f"episode {episode} lacks step {missing} but has step {later}"


def _bet_layout(mask: np.ndarray, layout: str, where: str) -> str:
    """The layout whose episodes are all prefixes of ones (mask is time-major as stored)."""
    gaps = {"time-major": _prefix_gap(mask.T), "episode-major": _prefix_gap(mask)}
    if layout != "auto":
        if gaps[layout] is not None:
            raise DataError(
                f"{where}: read {layout}, {_describe_gap(gaps[layout])}; each episode's "
                "existing steps must come first (a prefix of ones)"
            )
        return layout
    fits = [name for name, gap in gaps.items() if gap is None]
    if len(fits) == 1:
        return fits[0]
    if not fits:
        raise DataError(
            f"{where} is not a prefix of ones per episode in either layout (time-major: "
            f"{_describe_gap(gaps['time-major'])}; episode-major: "
            f"{_describe_gap(gaps['episode-major'])})"
        )
    raise DataError(
        f"{where} of shape {mask.shape} fits both the time-major (T, N) and the "
        "episode-major (N, T) layout; pass --layout time-major or --layout episode-major"
    )


def import_bet_kitchen(
    source: Path,
    dest: Path,
    *,
    force: bool = False,
    layout: str = "auto",
    progress: Progress | None = None,
) -> ImportResult:
    """A folder of BeT/VQ-BeT relay-kitchen arrays, time-major (T, N, D) or episode-major.

    `observations_seq.npy` (60 or 30 numbers per step; the first 30 are the state),
    `actions_seq.npy` (9) and `existence_mask.npy` (1 where a step exists). `layout="auto"`
    picks the axis order under which every episode's mask is a prefix of ones, and refuses
    when both or neither fit. Episodes without steps are skipped.
    """
    dest, source = Path(dest), Path(source)
    ensure_writable_target(dest, force)
    if layout not in LAYOUTS:
        raise DataError(f"layout must be one of {', '.join(LAYOUTS)}, not {layout!r}")
    if not source.is_dir():
        raise DataError(
            f"{source}: no such folder (a bet-kitchen folder holds {', '.join(BET_FILES)})"
        )
    obs, actions, mask = (_load_npy(source, name) for name in BET_FILES)
    for name, value in zip(BET_FILES, (obs, actions, mask), strict=True):
        _check_numeric(value.dtype, f"{source / name}")
    if obs.ndim != 3 or actions.ndim != 3 or mask.ndim != 2:
        raise DataError(
            f"{source}: expected observations_seq (T, N, D), actions_seq (T, N, 9) and "
            f"existence_mask (T, N), found {obs.shape}, {actions.shape} and {mask.shape}"
        )
    if not obs.shape[:2] == actions.shape[:2] == mask.shape:
        raise DataError(
            f"{source}: shapes disagree: observations_seq {obs.shape}, actions_seq "
            f"{actions.shape}, existence_mask {mask.shape} (the first two axes must match)"
        )
    if obs.shape[2] not in (30, 60):
        raise DataError(
            f"{source / 'observations_seq.npy'} has {obs.shape[2]} numbers per step; "
            "relay-kitchen observations have 60 (state 30, goal 30) or 30"
        )
    if actions.shape[2] != ACTION_DIM:
        raise DataError(
            f"{source / 'actions_seq.npy'} has {actions.shape[2]} numbers per step, "
            f"a kitchen action has {ACTION_DIM}"
        )
    if not np.isin(mask, (0, 1)).all():
        value = mask[~np.isin(mask, (0, 1))].flat[0].item()
        raise DataError(f"{source / 'existence_mask.npy'} must hold only 0 and 1, holds {value!r}")
    mask = mask.astype(bool)
    if not mask.any():
        raise DataError(f"{source / 'existence_mask.npy'}: no episode has any step")
    detected = _bet_layout(mask, layout, f"{source / 'existence_mask.npy'}")
    if detected == "time-major":  # view everything episode-major: (N, T, D)
        obs, actions, mask = obs.swapaxes(0, 1), actions.swapaxes(0, 1), mask.T
    lengths = mask.sum(axis=1)
    skipped = [int(i) for i in np.flatnonzero(lengths == 0)]

    def episodes() -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        for index, length in enumerate(lengths):
            if length:
                yield (
                    index,
                    {
                        "obs": kitchen_state(obs[index, :length]),
                        "action": np.asarray(actions[index, :length], dtype=np.float32),
                    },
                )

    return _write_kitchen(
        dest,
        force,
        source,
        episodes(),
        len(lengths) - len(skipped),
        {"obs": "observations_seq.npy", "action": "actions_seq.npy"},
        {
            "format": "bet-kitchen",
            "path": str(source.resolve()),
            "layout": detected,
            "skipped_empty_episodes": skipped,
        },
        progress,
    )


# ----- D4RL and Minari HDF5 files -------------------------------------------------------


def _dataset(h5py: Any, group: Any, name: str, source: Path) -> Any:
    if name not in group or not isinstance(group[name], h5py.Dataset):
        raise DataError(f"{source}: no dataset '{group.name.rstrip('/')}/{name}'")
    return group[name]


def _read(dataset: Any, source: Path) -> np.ndarray:
    try:
        return np.asarray(dataset[()])
    except Exception as exc:  # h5py raises OSError/KeyError for damaged datasets
        raise DataError(f"{source}: cannot read {dataset.name} ({exc})") from exc


def _d4rl_plan(h5py: Any, f: Any, source: Path) -> tuple[Any, Any, np.ndarray]:
    """The observations and actions datasets, and the cumulative episode ends."""
    observations = _dataset(h5py, f, "observations", source)
    actions = _dataset(h5py, f, "actions", source)
    flags = [f[name] for name in ("terminals", "timeouts") if name in f]
    if not flags:
        raise DataError(f"{source}: a D4RL file needs 'terminals' or 'timeouts' to end episodes")
    for value in (observations, actions, *flags):
        _check_numeric(value.dtype, f"{source}: {value.name}")
    steps = observations.shape[0] if observations.ndim else 0
    if observations.ndim != 2 or actions.ndim != 2 or steps == 0:
        raise DataError(
            f"{source}: expected observations (S, D) and actions (S, 9) with S > 0, "
            f"found {observations.shape} and {actions.shape}"
        )
    for value, ndim in [(actions, 2)] + [(flag, 1) for flag in flags]:
        if value.ndim != ndim or value.shape[0] != steps:
            raise DataError(
                f"{source}: {value.name} has shape {value.shape}, /observations has {steps} steps"
            )
    _check_obs_width(observations.shape[1], f"{source}: /observations")
    if actions.shape[1] != ACTION_DIM:
        raise DataError(
            f"{source}: /actions has {actions.shape[1]} numbers per step, "
            f"a kitchen action has {ACTION_DIM}"
        )
    done = np.zeros(steps, dtype=bool)
    for value in flags:
        done |= _read(value, source).astype(bool)
    done[-1] = True
    return observations, actions, (np.flatnonzero(done) + 1).astype(np.int64)


def _minari_episodes(h5py: Any, f: Any, source: Path) -> list[tuple[int, Any, Any]]:
    """(episode number, observation dataset, actions dataset) for each Minari episode."""
    numbered = sorted(
        (int(m.group(1)), name)
        for name in f
        if (m := MINARI_EPISODE.fullmatch(name)) and isinstance(f[name], h5py.Group)
    )
    plan = []
    for number, name in numbered:
        group = f[name]
        actions = _dataset(h5py, group, "actions", source)
        if "observations" not in group:
            raise DataError(f"{source}: no '{name}/observations'")
        observations = group["observations"]
        if isinstance(observations, h5py.Group):
            observations = _dataset(h5py, observations, "observation", source)
        for value in (observations, actions):
            _check_numeric(value.dtype, f"{source}: {value.name}")
        if observations.ndim != 2 or actions.ndim != 2:
            raise DataError(
                f"{source}: expected {observations.name} (T+1, D) and {actions.name} (T, 9), "
                f"found {observations.shape} and {actions.shape}"
            )
        if observations.shape[0] != actions.shape[0] + 1:
            raise DataError(
                f"{source}: {observations.name} has {observations.shape[0]} steps for "
                f"{actions.shape[0]} actions (Minari stores one observation more)"
            )
        _check_obs_width(observations.shape[1], f"{source}: {observations.name}")
        if actions.shape[1] != ACTION_DIM:
            raise DataError(
                f"{source}: {actions.name} has {actions.shape[1]} numbers per step, "
                f"a kitchen action has {ACTION_DIM}"
            )
        plan.append((number, observations, actions))
    return plan


def import_d4rl(
    source: Path, dest: Path, *, force: bool = False, progress: Progress | None = None
) -> ImportResult:
    """A Franka Kitchen HDF5 file in the D4RL layout or the Minari layout (detected).

    D4RL: flat `observations` (S, 60), `actions` (S, 9), `terminals` and `timeouts` (S,);
    an episode ends where either is true, and at the last step. Minari: `episode_<i>`
    groups of `actions` (T, 9) and `observations/observation` (T+1, 59), whose last
    observation is dropped. Needs h5py (`pip install h5py`).
    """
    dest, source = Path(dest), Path(source)
    ensure_writable_target(dest, force)
    h5py, f = open_hdf5(source, "d4rl", "kitchen")
    with f:
        if "observations" in f or "actions" in f:
            return _import_d4rl_flat(h5py, f, source, dest, force, progress)
        if any(MINARI_EPISODE.fullmatch(name) for name in f):
            return _import_minari(h5py, f, source, dest, force, progress)
        raise DataError(
            f"{source}: neither the D4RL layout (observations, actions, terminals, timeouts) "
            "nor the Minari layout (episode_<i> groups)"
        )


def _import_d4rl_flat(
    h5py: Any, f: Any, source: Path, dest: Path, force: bool, progress: Progress | None
) -> ImportResult:
    observations, actions, ends = _d4rl_plan(h5py, f, source)
    obs, act = _read(observations, source), _read(actions, source)

    def episodes() -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        start = 0
        for index, end in enumerate(ends):
            yield (
                index,
                {
                    "obs": kitchen_state(obs[start:end]),
                    "action": np.asarray(act[start:end], dtype=np.float32),
                },
            )
            start = int(end)

    return _write_kitchen(
        dest,
        force,
        source,
        episodes(),
        len(ends),
        {"obs": "observations", "action": "actions"},
        {"format": "d4rl", "path": str(source.resolve()), "layout": "d4rl"},
        progress,
    )


def _import_minari(
    h5py: Any, f: Any, source: Path, dest: Path, force: bool, progress: Progress | None
) -> ImportResult:
    plan = _minari_episodes(h5py, f, source)
    skipped = [number for number, _, actions in plan if actions.shape[0] == 0]
    if len(skipped) == len(plan):
        raise DataError(f"{source}: no Minari episode has any step")

    def episodes() -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        for number, observations, actions in plan:
            if actions.shape[0]:
                yield (
                    number,
                    {
                        "obs": kitchen_state(_read(observations, source)[:-1]),
                        "action": _read(actions, source).astype(np.float32),
                    },
                )

    return _write_kitchen(
        dest,
        force,
        source,
        episodes(),
        len(plan) - len(skipped),
        {"obs": "observations/observation", "action": "actions"},
        {
            "format": "d4rl",
            "path": str(source.resolve()),
            "layout": "minari",
            "skipped_empty_episodes": skipped,
        },
        progress,
    )


KITCHEN_IMPORTERS: dict[str, Callable[..., ImportResult]] = {
    "bet-kitchen": import_bet_kitchen,
    "d4rl": import_d4rl,
}
