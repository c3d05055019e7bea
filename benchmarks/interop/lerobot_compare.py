"""Compare what LeRobot's own reader returns for a dataset with an episode store.

Runs in an environment with LeRobot installed (see lerobot_check.sh). For every frame:
each numeric feature must equal the store's key exactly (flattened); camera frames are
compared as LeRobot returns them (floats in 0..1, scaled back to 0..255) and the largest
and mean absolute differences are reported (a codec's loss, when the store holds the
pixels the video was encoded from; zero when the store was decoded from the same video).

    python benchmarks/interop/lerobot_compare.py --lerobot DIR --store STORE.zarr \\
        --pairs action=action,observation.state=agent_pos --cameras observation.image=img
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
import zarr
from lerobot.datasets.lerobot_dataset import LeRobotDataset


def pairs(text: str) -> dict[str, str]:
    return dict(item.split("=", 1) for item in text.split(",") if item)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lerobot", type=Path, required=True)
    parser.add_argument("--store", type=Path, required=True)
    parser.add_argument("--pairs", default="", help="LeRobot feature=store key, numbers")
    parser.add_argument("--cameras", default="", help="LeRobot feature=store key, frames")
    parser.add_argument("--every", type=int, default=1, help="Compare every Nth frame's pixels")
    parser.add_argument("--fps", type=float, help="The store's fps, where it records none")
    args = parser.parse_args()
    began = time.perf_counter()
    dataset = LeRobotDataset("local/compare", root=args.lerobot)
    group = zarr.open_group(str(args.store), mode="r")
    ends = np.asarray(group["meta/episode_ends"][:])
    lengths = np.diff(np.concatenate([[0], ends]))
    report: dict = {
        "lerobot_episodes": dataset.num_episodes,
        "store_episodes": int(len(ends)),
        "lerobot_frames": dataset.num_frames,
        "store_frames": int(ends[-1]),
        "lerobot_fps": dataset.fps,
        "store_fps": group.attrs.get("fps") or args.fps,
        "lengths_equal": bool(np.array_equal(np.asarray(dataset.meta.episodes["length"]), lengths)),
        "numbers_equal": {},
        "frames": {},
    }
    table = dataset.hf_dataset.with_format("numpy")
    for feature, key in pairs(args.pairs).items():
        theirs = np.stack(table[feature]).reshape(dataset.num_frames, -1)
        ours = np.asarray(group[f"data/{key}"][:]).reshape(len(theirs), -1)
        report["numbers_equal"][feature] = bool(np.array_equal(theirs, ours.astype(theirs.dtype)))
    cameras = pairs(args.cameras)
    stores = {key: group[f"data/{key}"] for key in cameras.values()}
    worst = {feature: 0.0 for feature in cameras}
    total = {feature: 0.0 for feature in cameras}
    compared = range(0, dataset.num_frames, args.every)
    for index in compared:
        item = dataset[index]
        for feature, key in cameras.items():
            theirs = torch.round(item[feature] * 255).to(torch.float32).permute(1, 2, 0).numpy()
            ours = np.asarray(stores[key][index], dtype=np.float32)
            diff = np.abs(theirs - ours)
            worst[feature] = max(worst[feature], float(diff.max()))
            total[feature] += float(diff.mean())
    for feature in cameras:
        report["frames"][feature] = {
            "max_abs_diff": worst[feature],
            "mean_abs_diff": total[feature] / len(compared),
            "frames_compared": len(compared),
        }
    report["seconds"] = round(time.perf_counter() - began, 1)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
