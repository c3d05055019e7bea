"""LeRobotDataset v3.0 on disk: the paths, the features' kinds, and the metadata readers.

meta/info.json                      codebase_version, fps, features, data_path, video_path
meta/tasks.parquet                  one row per task: its text (the index) and task_index
meta/episodes/chunk-*/file-*.parquet  one row per episode: length, tasks, where its rows
                                    and its video frames lie
data/chunk-*/file-*.parquet         the frames: one column per non-video feature
videos/<key>/chunk-*/file-*.mp4     each camera's frames, episodes one after another
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vqbet_cli.errors import DataError, UsageError

CODEBASE_VERSION = "v3.0"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = EPISODES_DIR + "/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
# Columns every frame has; the importer checks them and keeps task_index only.
FRAME_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
NUMERIC_DTYPES = ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8",
                  "bool")  # fmt: skip


def require_pyarrow() -> Any:
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as exc:
        raise UsageError(
            "LeRobot datasets need pyarrow: pip install 'vqbet-cli[lerobot]' (or pip install "
            "pyarrow av)"
        ) from exc
    return pyarrow


@dataclass(frozen=True)
class Feature:
    name: str
    dtype: str
    shape: tuple[int, ...]

    @property
    def is_video(self) -> bool:
        return self.dtype == "video"

    @property
    def is_image(self) -> bool:
        return self.dtype == "image"


def read_info(root: Path) -> dict[str, Any]:
    """meta/info.json of a v3 dataset; older or unknown layouts refused in one line."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: no such dataset directory")
    path = root / INFO_PATH
    if not path.is_file():
        raise DataError(f"{root}: not a LeRobot dataset (no {INFO_PATH})")
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: unreadable ({exc})") from exc
    version = str(info.get("codebase_version", "unknown"))
    if not version.startswith("v3."):
        raise DataError(
            f"{root}: LeRobot dataset version {version}; this importer reads v3.x "
            "(LeRobot converts older ones with its convert_dataset_v21_to_v30 script)"
        )
    for key in ("fps", "features"):
        if key not in info:
            raise DataError(f"{path}: no '{key}'")
    return info


def features_of(info: dict[str, Any]) -> list[Feature]:
    features = []
    for name, spec in info["features"].items():
        if not isinstance(spec, dict) or "dtype" not in spec or "shape" not in spec:
            raise DataError(f"{INFO_PATH}: feature '{name}' has no dtype or shape")
        features.append(Feature(name, str(spec["dtype"]), tuple(int(s) for s in spec["shape"])))
    return features


def read_table(path: Path) -> Any:
    """One parquet file as a pyarrow table, a damaged file refused in one line."""
    pa = require_pyarrow()
    if not path.is_file():
        raise DataError(f"{path}: missing (named by the dataset's metadata)")
    try:
        return pa.parquet.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise DataError(f"{path}: not a readable parquet file ({exc})") from exc


def read_episodes(root: Path) -> list[dict[str, Any]]:
    """Every row of meta/episodes, ordered by episode_index, without the stats columns."""
    files = sorted((Path(root) / EPISODES_DIR).glob("chunk-*/file-*.parquet"))
    if not files:
        raise DataError(f"{root}: no episode table ({EPISODES_DIR}/chunk-*/file-*.parquet)")
    rows: list[dict[str, Any]] = []
    for path in files:
        table = read_table(path)
        keep = [c for c in table.column_names if not c.startswith("stats/")]
        rows.extend(table.select(keep).to_pylist())
    for needed in ("episode_index", "length"):
        if rows and needed not in rows[0]:
            raise DataError(f"{root}: the episode table has no '{needed}' column")
    rows.sort(key=lambda row: int(row["episode_index"]))
    return rows


def read_tasks(root: Path) -> list[str]:
    """The task texts, position = task_index (pandas writes the text as the table's index)."""
    path = Path(root) / TASKS_PATH
    if not path.exists():
        return []
    table = read_table(path)
    if "task_index" not in table.column_names:
        raise DataError(f"{path}: no task_index column")
    text_columns = [c for c in table.column_names if c != "task_index"]
    if not text_columns:
        raise DataError(f"{path}: no column with the tasks' text")
    texts = table.column(text_columns[0]).to_pylist()
    indices = table.column("task_index").to_pylist()
    tasks = [""] * len(texts)
    for index, text in zip(indices, texts, strict=True):
        if not 0 <= int(index) < len(texts):
            raise DataError(f"{path}: task_index {index} out of range")
        tasks[int(index)] = str(text)
    return tasks
