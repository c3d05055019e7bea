"""Peak memory of `vqbet data import --format lerobot` on a generated data set of several GB.

Writes (once) a LeRobotDataset v3 of random numbers in LeRobot's layout: EPISODES episodes of
FRAMES frames, a state of STATE float32s and a 7-number action per frame, in parquet files of
about 100 MB as LeRobot's writer splits them; then imports it in a child process and reports
the child's peak resident memory beside the data set's size.

    python benchmarks/interop/lerobot_import_memory.py --gb 3 --work runs/bigimport
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vqbet_cli.data.lerobot_layout import DATA_PATH, EPISODES_PATH, INFO_PATH, TASKS_PATH

STATE = 512
ACTION = 7
FRAMES = 500
FPS = 10
FILE_BYTES = 100 << 20


def _vector(values: np.ndarray) -> pa.Array:
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def write_dataset(root: Path, episodes: int, seed: int = 0) -> int:
    """The generated data set at `root`; its size in bytes."""
    rng = np.random.default_rng(seed)
    rows, file, writer, written = [], 0, None, 0
    for index in range(episodes):
        frame = np.arange(FRAMES, dtype=np.int64)
        table = pa.table(
            {
                "observation.state": _vector(rng.standard_normal((FRAMES, STATE), np.float32)),
                "action": _vector(rng.standard_normal((FRAMES, ACTION), np.float32)),
                "timestamp": pa.array((frame / FPS).astype(np.float32)),
                "frame_index": pa.array(frame),
                "episode_index": pa.array(np.full(FRAMES, index, np.int64)),
                "index": pa.array(index * FRAMES + frame),
                "task_index": pa.array(np.zeros(FRAMES, np.int64)),
            }
        )
        if writer is not None and written >= FILE_BYTES:
            writer.close()
            writer, file, written = None, file + 1, 0
        if writer is None:
            path = root / DATA_PATH.format(chunk_index=0, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = pq.ParquetWriter(path, table.schema)
        writer.write_table(table)
        written += table.nbytes
        rows.append(
            {
                "episode_index": index,
                "tasks": ["generated"],
                "length": FRAMES,
                "data/chunk_index": 0,
                "data/file_index": file,
                "dataset_from_index": index * FRAMES,
                "dataset_to_index": (index + 1) * FRAMES,
            }
        )
    writer.close()
    path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), path)
    pq.write_table(pa.table({"task_index": [0], "task": ["generated"]}), root / TASKS_PATH)
    scalar = {"shape": [1], "names": None}
    features = {
        "observation.state": {"dtype": "float32", "shape": [STATE], "names": None},
        "action": {"dtype": "float32", "shape": [ACTION], "names": None},
        "timestamp": {"dtype": "float32", **scalar},
        **{k: {"dtype": "int64", **scalar} for k in ("frame_index", "episode_index", "index")},
        "task_index": {"dtype": "int64", **scalar},
    }
    info = {
        "codebase_version": "v3.0",
        "fps": FPS,
        "total_episodes": episodes,
        "total_frames": episodes * FRAMES,
        "features": features,
        "data_path": DATA_PATH,
    }
    (root / INFO_PATH).write_text(json.dumps(info, indent=2))
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gb", type=float, default=3.0, help="Raw size of the numbers.")
    parser.add_argument("--work", type=Path, default=Path("runs/bigimport"))
    args = parser.parse_args()
    episodes = int(args.gb * 1e9 / (FRAMES * (STATE + ACTION) * 4))
    root, dest = args.work / "lerobot", args.work / "imported.zarr"
    if not (root / INFO_PATH).exists():
        shutil.rmtree(root, ignore_errors=True)
        began = time.perf_counter()
        size = write_dataset(root, episodes)
        print(f"wrote {root}: {size / 1e9:.2f} GB in {time.perf_counter() - began:.0f} s")
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    shutil.rmtree(dest, ignore_errors=True)
    command = ["vqbet", "data", "import", str(root), "--format", "lerobot", "--out", str(dest)]
    began = time.perf_counter()
    subprocess.run(command, check=True, stdout=sys.stderr)
    seconds = time.perf_counter() - began
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    stored = sum(p.stat().st_size for p in dest.rglob("*") if p.is_file())
    report = {
        "command": " ".join(command),
        "episodes": episodes,
        "frames": episodes * FRAMES,
        "dataset_gb": round(size / 1e9, 2),
        "store_gb": round(stored / 1e9, 2),
        "import_s": round(seconds, 1),
        "peak_rss_mb": round(peak_kb / 1024, 1),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
