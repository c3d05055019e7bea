"""`vqbet data import DIR --format lerobot`: a local LeRobotDataset v3 into an episode store.

One episode at a time: its rows are read from the parquet batches they lie in and its
camera frames decoded from the mp4 files, so memory stays bounded by the longest episode
whatever the dataset's size. Every frame's index and timestamp is checked against the
episode table and the declared fps; every value must be finite.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
from vqbet_cli.data.importers import ImportResult, Progress, _check_finite, as_pixels
from vqbet_cli.data.lerobot_layout import (
    DATA_PATH,
    FRAME_COLUMNS,
    NUMERIC_DTYPES,
    VIDEO_PATH,
    Feature,
    features_of,
    read_episodes,
    read_info,
    read_tasks,
    require_pyarrow,
)
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.video import TIME_TOLERANCE_S, FrameReader, decodable
from vqbet_cli.errors import DataError, UsageError

# Rows read from a parquet file at a time.
BATCH_ROWS = 8192


class _Rows:
    """The rows of one parquet data file, handed out in order, a batch at a time."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        pa = require_pyarrow()
        if not path.is_file():
            raise DataError(f"{path}: missing (named by the episode table); nothing was written")
        try:
            self._file = pa.parquet.ParquetFile(path)
            missing = [c for c in columns if c not in self._file.schema_arrow.names]
            self._batches = self._file.iter_batches(batch_size=BATCH_ROWS, columns=columns)
        except (OSError, pa.ArrowException) as exc:
            raise DataError(f"{path}: not a readable parquet file ({exc})") from exc
        if missing:
            raise DataError(f"{path}: no column {', '.join(missing)}; nothing was written")
        self.path = path
        self._pending: list[Any] = []
        self._held = 0

    def take(self, count: int) -> Any:
        pa = require_pyarrow()
        while self._held < count:
            batch = next(self._batches, None)
            if batch is None:
                raise DataError(
                    f"{self.path}: ends {count - self._held} rows before the episode table "
                    "says; nothing was written"
                )
            self._pending.append(batch)
            self._held += batch.num_rows
        table = pa.Table.from_batches(self._pending)
        taken, rest = table.slice(0, count), table.slice(count)
        self._pending, self._held = rest.to_batches(), rest.num_rows
        return taken


def _numeric(column: Any, feature: Feature, rows: int, where: str) -> np.ndarray:
    """A parquet column (scalars or nested fixed-size lists) as an array (rows, *shape)."""
    pa = require_pyarrow()
    values = column.combine_chunks() if hasattr(column, "combine_chunks") else column
    while pa.types.is_list(values.type) or pa.types.is_fixed_size_list(values.type):
        values = values.flatten()
    flat = values.to_numpy(zero_copy_only=False)
    shape = feature.shape
    if flat.size != rows * int(np.prod(shape)):
        raise DataError(
            f"{where}: '{feature.name}' holds {flat.size} numbers for {rows} frames, its "
            f"declared shape is {list(feature.shape)}; nothing was written"
        )
    return flat.reshape(rows, *shape).astype(feature.dtype, copy=False)


def _images(column: Any, feature: Feature, where: str) -> np.ndarray:
    """An `image` feature's PNG/JPEG cells ({bytes, path} structs) as uint8 frames."""
    from PIL import Image

    frames = []
    for cell in column.to_pylist():
        data = cell.get("bytes") if isinstance(cell, dict) else None
        if not data:
            raise DataError(f"{where}: '{feature.name}' has a frame without embedded bytes")
        with Image.open(io.BytesIO(data)) as image:
            frames.append(np.asarray(image.convert("RGB")))
    return np.stack(frames)


def _check_frames(table: Any, episode: dict[str, Any], fps: float, where: str) -> None:
    """Frame indices 0..n-1, the episode's index, timestamps at frame_index / fps."""
    n = int(episode["length"])
    index = int(episode["episode_index"])
    frame_index = table.column("frame_index").to_numpy()
    episode_index = table.column("episode_index").to_numpy()
    if not (episode_index == index).all():
        other = int(episode_index[np.flatnonzero(episode_index != index)[0]])
        raise DataError(
            f"{where}: episode {index}'s rows hold frames of episode {other}: the episode "
            "table and the data files disagree; nothing was written"
        )
    if not np.array_equal(frame_index, np.arange(n)):
        raise DataError(f"{where}: episode {index}'s frame_index is not 0..{n - 1}")
    timestamps = table.column("timestamp").to_numpy().astype(np.float64)
    off = np.abs(timestamps - frame_index / fps)
    # float32 timestamps: allow their rounding on top of the tolerance.
    slack = TIME_TOLERANCE_S + np.abs(timestamps) * np.finfo(np.float32).eps
    if (off > slack).any():
        k = int(np.flatnonzero(off > slack)[0])
        raise DataError(
            f"{where}: episode {index} frame {k} has timestamp {timestamps[k]:.4f} s, "
            f"{fps:g} fps puts it at {k / fps:.4f} s; nothing was written"
        )


def _video_location(episode: dict[str, Any], key: str, root: Path) -> tuple[Path, float]:
    fields = [f"videos/{key}/{name}" for name in ("chunk_index", "file_index", "from_timestamp")]
    if any(episode.get(field) is None for field in fields):
        raise DataError(
            f"{root}: episode {episode['episode_index']} does not say where its '{key}' "
            "frames are (videos/... columns of the episode table); nothing was written"
        )
    chunk, file, start = (episode[field] for field in fields)
    path = root / VIDEO_PATH.format(video_key=key, chunk_index=int(chunk), file_index=int(file))
    return path, float(start)


def _check_codecs(root: Path, info: dict[str, Any], videos: list[Feature]) -> None:
    for feature in videos:
        codec = (info["features"][feature.name].get("info") or {}).get("video.codec")
        if codec is not None and not decodable(str(codec)):
            raise DataError(
                f"{root}: '{feature.name}' is encoded as '{codec}', which PyAV here cannot "
                "decode; nothing was written"
            )


def _key_names(features: list[str], rename: dict[str, str], root: Path) -> dict[str, str]:
    """Feature name -> store key; a rename of an unknown feature, or onto a name taken,
    is refused."""
    unknown = sorted(set(rename) - set(features))
    if unknown:
        raise UsageError(
            f"{root}: --rename names no feature {', '.join(unknown)} (features: "
            f"{', '.join(features)})"
        )
    keys = {name: rename.get(name, name) for name in features}
    taken = [*keys.values(), "obs", "task_index"]
    clashes = sorted({k for k in taken if taken.count(k) > 1})
    if clashes:
        raise UsageError(f"{root}: --rename gives several arrays the key {', '.join(clashes)}")
    return keys


def import_lerobot(
    source: Path,
    dest: Path,
    *,
    force: bool = False,
    progress: Progress | None = None,
    env: str | None = None,
    rename: Mapping[str, str] | None = None,
) -> ImportResult:
    """A LeRobotDataset v3 directory. Keys keep LeRobot's feature names, or the names
    `rename` gives them (feature -> key, for an environment whose observation parts are
    named otherwise). The store's observation key is the one `observation.*` feature of
    numbers, or, where there are several, `obs`: them side by side; `task_index` is kept
    per frame with the task texts in the store's attributes."""
    dest, root = Path(dest), Path(source)
    ensure_writable_target(dest, force)
    info = read_info(root)
    fps = float(info["fps"])
    if not fps > 0:
        raise DataError(f"{root}: fps {info['fps']} in meta/info.json is not positive")
    features = [f for f in features_of(info) if f.name not in FRAME_COLUMNS]
    videos = [f for f in features if f.is_video]
    images = [f for f in features if f.is_image]
    numbers = [f for f in features if f.dtype in NUMERIC_DTYPES]
    skipped = [f.name for f in features if f not in (*videos, *images, *numbers)]
    observed = [f for f in numbers if f.name.startswith("observation.")]
    _check_codecs(root, info, videos)
    key_of = _key_names([f.name for f in (*numbers, *images, *videos)], dict(rename or {}), root)
    episodes = read_episodes(root)
    tasks = read_tasks(root)
    columns = [*FRAME_COLUMNS, *(f.name for f in (*numbers, *images))]
    data_template = info.get("data_path", DATA_PATH)

    # One observation feature is the observation key itself; several go side by side
    # into `obs`.
    obs_keys = [key_of[f.name] for f in observed] if len(observed) == 1 else ["obs"]
    with atomic_directory(dest, force=force) as tmp:
        out = EpisodeStore.create(
            tmp,
            env=env,
            fps=fps,
            obs_keys=obs_keys if observed else [],
            action_keys=[key_of["action"]] if any(f.name == "action" for f in numbers) else [],
            image_keys=[key_of[f.name] for f in (*videos, *images)],
            attrs={
                "source": {
                    "format": "lerobot",
                    "version": info["codebase_version"],
                    "path": str(root.resolve()),
                    "robot_type": info.get("robot_type"),
                    "obs_parts": [
                        {"key": key_of[f.name], "width": int(np.prod(f.shape))} for f in observed
                    ],
                    "features": key_of,
                    "skipped_features": skipped,
                },
                "tasks": tasks,
            },
        )
        rows: dict[str, _Rows] = {}
        readers: dict[str, FrameReader] = {}
        try:
            for done, episode in enumerate(episodes, start=1):
                arrays = _episode(
                    root, episode, data_template, columns, numbers, images, videos, fps, rows,
                    readers,
                )  # fmt: skip
                if len(observed) > 1:
                    arrays["obs"] = np.concatenate(
                        [arrays[f.name].reshape(len(arrays[f.name]), -1) for f in observed],
                        axis=1,
                    ).astype(np.float32)
                arrays = {key_of.get(name, name): value for name, value in arrays.items()}
                _check_finite(arrays, int(episode["episode_index"]), root)
                out.append_episode(arrays, {"episode_index": int(episode["episode_index"])})
                if progress:
                    progress(done, len(episodes))
        finally:
            for reader in readers.values():
                reader.close()
        if out.n_episodes == 0:
            raise DataError(f"{root}: the dataset holds no episodes; nothing was written")
        out.close()
        result = ImportResult(dest, out.n_episodes, out.n_steps, out.keys)
    return result


def _episode(
    root: Path,
    episode: dict[str, Any],
    data_template: str,
    columns: list[str],
    numbers: list[Feature],
    images: list[Feature],
    videos: list[Feature],
    fps: float,
    rows: dict[str, _Rows],
    readers: dict[str, FrameReader],
) -> dict[str, np.ndarray]:
    """One episode's arrays by store key, every frame checked."""
    n, index = int(episode["length"]), int(episode["episode_index"])
    place = (int(episode.get("data/chunk_index", 0)), int(episode.get("data/file_index", 0)))
    path = root / data_template.format(chunk_index=place[0], file_index=place[1])
    # Episodes come in order, so one data file is open at a time.
    if rows.get("current") is None or rows["current"].path != path:
        rows["current"] = _Rows(path, columns)
    table = rows["current"].take(n)
    where = str(path)
    _check_frames(table, episode, fps, where)
    arrays: dict[str, np.ndarray] = {
        f.name: _numeric(table.column(f.name), f, n, where) for f in numbers
    }
    arrays["task_index"] = table.column("task_index").to_numpy().astype(np.int64)
    for feature in images:
        arrays[feature.name] = as_pixels(
            _images(table.column(feature.name), feature, where), where, index
        )
    for feature in videos:
        path, start = _video_location(episode, feature.name, root)
        reader = readers.get(feature.name)
        if reader is None or reader.path != path:
            if not path.is_file():
                raise DataError(
                    f"{path}: missing (episode {index}'s '{feature.name}' frames); "
                    "nothing was written"
                )
            if reader is not None:
                reader.close()
            reader = readers[feature.name] = FrameReader(path)
        frames = reader.frames(start, n, fps, f"episode {index}")
        if tuple(frames.shape[1:]) != feature.shape[-3:] and tuple(frames.shape[1:]) != tuple(
            feature.shape[i] for i in (1, 2, 0)
        ):
            raise DataError(
                f"{path}: frames of {frames.shape[1:]} where info.json declares "
                f"{list(feature.shape)} for '{feature.name}'; nothing was written"
            )
        arrays[feature.name] = frames
    return arrays
