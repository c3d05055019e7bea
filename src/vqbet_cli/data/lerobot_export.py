"""`vqbet data export STORE --format lerobot --out DIR`: an episode store as a LeRobotDataset v3.

Written one episode at a time (bounded memory) into a temporary folder that becomes DIR
only when complete. Feature names follow LeRobot's conventions: the action key is
`action`, camera keys become `observation.images.<key>` (mp4, one file holding many
episodes as LeRobot's recorder writes them), other keys `observation.<key>` (`state` and
the observation key `obs` become `observation.state`); names with a dot are kept. Numbers
of more than one axis are flattened (LeRobot's parquet columns are vectors).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
from vqbet_cli.data.demonstrations import role_key
from vqbet_cli.data.importers import as_pixels
from vqbet_cli.data.lerobot_layout import (
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    INFO_PATH,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_PATH,
    require_pyarrow,
)
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.video import FrameWriter
from vqbet_cli.errors import DataError, UsageError

Progress = Callable[[int, int], None]
CHUNK_SIZE = 1000  # files per chunk folder, as LeRobot
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200


@dataclass(frozen=True)
class ExportResult:
    path: Path
    episodes: int
    frames: int
    features: list[str]


def _rgb(frames: np.ndarray) -> np.ndarray:
    """Grey frames repeated to three channels: the streams are encoded from RGB."""
    return np.repeat(frames, 3, axis=-1) if frames.shape[-1] == 1 else frames


def _next_file(chunk: int, file: int) -> tuple[int, int]:
    return (chunk + 1, 0) if file == CHUNK_SIZE - 1 else (chunk, file + 1)


def feature_names(store: EpisodeStore) -> dict[str, str]:
    """Store key -> LeRobot feature name, for every key that is exported."""
    keys = [k for k in store.keys if k != "task_index"]
    try:
        action = role_key(store, "action", "action")
    except DataError:
        action = None
    # Camera frames: 4-axis arrays of 1 or 3 channels (Diffusion Policy keeps them as
    # floats of whole numbers; as_pixels converts those exactly or refuses).
    images = set(store.role("image")) | {
        k for k in keys if store.array(k).ndim == 4 and store.array(k).shape[-1] in (1, 3)
    }
    derived_obs = bool((store.attrs.get("source") or {}).get("obs_parts"))
    names = {}
    for key in keys:
        if key == "obs" and derived_obs:
            continue  # the observation parts side by side: they are exported themselves
        if "." in key:
            names[key] = key
        elif key == action:
            names[key] = "action"
        elif key in images:
            names[key] = f"observation.images.{key}"
        elif key == "state" or (key == "obs" and "state" not in keys):
            names[key] = "observation.state"
        else:
            names[key] = f"observation.{key}"
    return names


@dataclass
class _Stats:
    """Running min, max, mean and std of one feature (images per channel, in 0..1)."""

    image: bool
    count: int = 0
    total: Any = 0.0
    squares: Any = 0.0
    low: Any = None
    high: Any = None

    def add(self, values: np.ndarray) -> None:
        if self.image:
            values = values.reshape(-1, values.shape[-1]) / 255.0
        else:
            values = values.reshape(len(values), -1).astype(np.float64)
        self.count += len(values)
        self.total = self.total + values.sum(axis=0)
        self.squares = self.squares + np.square(values).sum(axis=0)
        low, high = values.min(axis=0), values.max(axis=0)
        self.low = low if self.low is None else np.minimum(self.low, low)
        self.high = high if self.high is None else np.maximum(self.high, high)

    def as_json(self, frames: int) -> dict[str, Any]:
        mean = self.total / self.count
        std = np.sqrt(np.maximum(self.squares / self.count - mean**2, 0.0))

        def shaped(value: Any) -> list[Any]:
            array = np.asarray(value, dtype=np.float64)
            return array.reshape(-1, 1, 1).tolist() if self.image else array.tolist()

        return {
            "min": shaped(self.low),
            "max": shaped(self.high),
            "mean": shaped(mean),
            "std": shaped(std),
            "count": [frames],
        }


@dataclass
class _Files:
    """The chunk/file index of the file being written, and its size so far."""

    chunk: int = 0
    file: int = 0
    size: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def _tasks_table(tasks: list[str]) -> Any:
    """meta/tasks.parquet as pandas writes it: the text as the index, task_index a column
    (LeRobot reads it with pandas and looks tasks up by the index)."""
    pa = require_pyarrow()
    table = pa.table(
        {"task_index": pa.array(range(len(tasks)), pa.int64()), "__index_level_0__": tasks}
    )
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": "__index_level_0__",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def export_lerobot(
    source: Path,
    dest: Path,
    *,
    force: bool = False,
    progress: Progress | None = None,
    fps: float | None = None,
    codec: str = "h264",
    crf: int = 18,
    robot_type: str | None = None,
) -> ExportResult:
    """Write `source` (an episode store) as a LeRobotDataset v3 directory at `dest`."""
    pa = require_pyarrow()
    dest = Path(dest)
    ensure_writable_target(dest, force)
    store = EpisodeStore.open(source)
    rate = fps if fps is not None else store.fps
    if rate is None or not float(rate).is_integer() or rate <= 0:
        raise UsageError(
            f"{source}: LeRobot datasets need a whole-number fps; the store records "
            f"{store.fps!r} (pass --fps)"
        )
    rate = int(rate)
    names = feature_names(store)
    if not names:
        raise DataError(f"{source}: no keys to export")
    images = [k for k, n in names.items() if n.startswith("observation.images.")]
    numbers = [k for k in names if k not in images]
    tasks = list(store.attrs.get("tasks") or [store.env or "demonstration"])
    task_of = "task_index" in store.keys

    with atomic_directory(dest, force=force) as tmp:
        stats = {k: _Stats(image=k in images) for k in names}
        data_at = _Files()
        writer: Any = None
        videos: dict[str, FrameWriter] = {}
        video_at = {k: _Files() for k in images}
        video_info: dict[str, dict[str, Any]] = {}
        episodes: list[dict[str, Any]] = []
        frames = 0
        try:
            for index in range(store.n_episodes):
                arrays = store.episode(index, [*names, *(["task_index"] if task_of else [])])
                for key in images:
                    arrays[key] = _rgb(as_pixels(arrays[key], f"{source}: data/{key}", index))
                n = len(next(iter(arrays.values())))
                table = _frame_table(pa, arrays, names, numbers, index, frames, n, rate, task_of)
                if writer is not None and data_at.size + table.nbytes > DATA_FILE_MB << 20:
                    writer.close()
                    writer = None
                    data_at = _Files(*_next_file(data_at.chunk, data_at.file))
                if writer is None:
                    path = tmp / DATA_PATH.format(
                        chunk_index=data_at.chunk, file_index=data_at.file
                    )
                    path.parent.mkdir(parents=True, exist_ok=True)
                    writer = pa.parquet.ParquetWriter(path, table.schema, compression="snappy")
                writer.write_table(table)
                data_at.size += table.nbytes
                row: dict[str, Any] = {
                    "episode_index": index,
                    "tasks": sorted({tasks[int(t)] for t in arrays["task_index"]})
                    if task_of
                    else [tasks[0]],
                    "length": n,
                    "data/chunk_index": data_at.chunk,
                    "data/file_index": data_at.file,
                    "dataset_from_index": frames,
                    "dataset_to_index": frames + n,
                }
                for key in images:
                    at = video_at[key]
                    current = videos.get(key)
                    if current is not None and current.bytes >= VIDEO_FILE_MB << 20:
                        current.close()
                        videos.pop(key)
                        video_at[key] = at = _Files(*_next_file(at.chunk, at.file))
                    if key not in videos:
                        path = tmp / VIDEO_PATH.format(
                            video_key=names[key], chunk_index=at.chunk, file_index=at.file
                        )
                        videos[key] = FrameWriter(path, rate, codec=codec, crf=crf)
                    start = videos[key].seconds
                    videos[key].write(arrays[key])
                    video_info.setdefault(key, videos[key].info())
                    row.update(
                        {
                            f"videos/{names[key]}/chunk_index": at.chunk,
                            f"videos/{names[key]}/file_index": at.file,
                            f"videos/{names[key]}/from_timestamp": start,
                            f"videos/{names[key]}/to_timestamp": videos[key].seconds,
                        }
                    )
                row["meta/episodes/chunk_index"] = 0
                row["meta/episodes/file_index"] = 0
                episodes.append(row)
                for key in names:
                    stats[key].add(arrays[key])
                frames += n
                if progress:
                    progress(index + 1, store.n_episodes)
        finally:
            if writer is not None:
                writer.close()
            for video in videos.values():
                video.close()
        if not episodes:
            raise DataError(f"{source}: the store holds no episodes; nothing was written")
        path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pa.parquet.write_table(pa.Table.from_pylist(episodes), path)
        pa.parquet.write_table(_tasks_table(tasks), tmp / TASKS_PATH)
        features = _features(store, names, images, video_info)
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": robot_type or store.env,
            "total_episodes": len(episodes),
            "total_frames": frames,
            "total_tasks": len(tasks),
            "chunks_size": CHUNK_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB,
            "video_files_size_in_mb": VIDEO_FILE_MB,
            "fps": rate,
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if images else None,
            "features": features,
        }
        (tmp / INFO_PATH).write_text(json.dumps(info, indent=4) + "\n")
        stats_json = {names[k]: s.as_json(frames) for k, s in stats.items()}
        (tmp / STATS_PATH).write_text(json.dumps(stats_json, indent=4) + "\n")
    return ExportResult(dest, len(episodes), frames, sorted(names.values()))


def _frame_table(
    pa: Any,
    arrays: dict[str, np.ndarray],
    names: dict[str, str],
    numbers: list[str],
    episode: int,
    first: int,
    n: int,
    fps: int,
    task_of: bool,
) -> Any:
    columns: dict[str, Any] = {}
    for key in numbers:
        values = arrays[key].reshape(n, -1)
        if values.shape[1] == 1:
            columns[names[key]] = pa.array(values[:, 0])
        else:
            flat = pa.array(values.reshape(-1))
            columns[names[key]] = pa.FixedSizeListArray.from_arrays(flat, values.shape[1])
    frame_index = np.arange(n, dtype=np.int64)
    columns["timestamp"] = pa.array((frame_index / fps).astype(np.float32))
    columns["frame_index"] = pa.array(frame_index)
    columns["episode_index"] = pa.array(np.full(n, episode, dtype=np.int64))
    columns["index"] = pa.array(first + frame_index)
    task = arrays["task_index"].astype(np.int64) if task_of else np.zeros(n, dtype=np.int64)
    columns["task_index"] = pa.array(task)
    return pa.table(columns)


def _features(
    store: EpisodeStore,
    names: dict[str, str],
    images: list[str],
    video_info: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    features: dict[str, Any] = {}
    for key, name in names.items():
        array = store.array(key)
        if key in images:
            height, width = (int(s) for s in array.shape[1:3])
            channels = 3
            features[name] = {
                "dtype": "video",
                "shape": [height, width, channels],
                "names": ["height", "width", "channels"],
                "info": video_info[key],
            }
        else:
            width = int(np.prod(array.shape[1:]))
            dtype = "float32" if array.dtype == np.float32 else str(array.dtype)
            features[name] = {"dtype": dtype, "shape": [width], "names": None}
    scalar = {"shape": [1], "names": None}
    features["timestamp"] = {"dtype": "float32", **scalar}
    for column in ("frame_index", "episode_index", "index", "task_index"):
        features[column] = {"dtype": "int64", **scalar}
    return features
