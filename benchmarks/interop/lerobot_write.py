"""Write PushT demos as a LeRobotDataset v3 with LeRobot's own writer.

Runs in an environment with LeRobot installed (see lerobot_check.sh), not in vqbet's:
one state feature (the agent's x, y), one action and one camera (96x96 mp4, LeRobot's
default encoder), so that `vqbet data import --format lerobot` can be checked against
data it did not write itself.

    python benchmarks/interop/lerobot_write.py --zarr PUSHT.zarr --episodes 50 --out DIR
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import zarr
from lerobot.datasets.lerobot_dataset import LeRobotDataset

TASK = "Push the T-shaped block onto the target."


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--zarr", type=Path, required=True, help="Diffusion Policy's PushT store.")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    group = zarr.open_group(str(args.zarr), mode="r")
    ends = np.asarray(group["meta/episode_ends"][:])
    features = {
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        "observation.image": {
            "dtype": "video",
            "shape": (96, 96, 3),
            "names": ["height", "width", "channels"],
        },
    }
    dataset = LeRobotDataset.create(
        "local/pusht-lerobot", fps=10, root=args.out, features=features, use_videos=True
    )
    start = 0
    for end in ends[: args.episodes]:
        state = np.asarray(group["data/state"][start:end], dtype=np.float32)
        action = np.asarray(group["data/action"][start:end], dtype=np.float32)
        frames = np.asarray(group["data/img"][start:end]).astype(np.uint8)
        for k in range(len(state)):
            dataset.add_frame(
                {
                    "observation.state": state[k, :2].copy(),
                    "action": action[k].copy(),
                    "observation.image": frames[k],
                    "task": TASK,
                }
            )
        dataset.save_episode()
        start = int(end)
    dataset.finalize()
    meta = dataset.meta
    print(f"wrote {args.out}: {meta.total_episodes} episodes, {meta.total_frames} frames")


if __name__ == "__main__":
    main()
