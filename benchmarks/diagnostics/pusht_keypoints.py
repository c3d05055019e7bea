"""How well the environment's keypoints, computed from each recorded state, match the
recorded `data/keypoint` of the PushT demos.

    python benchmarks/diagnostics/pusht_keypoints.py [PATH] [--json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.pusht.env import keypoints_from_states

DEFAULT = Path(__file__).resolve().parents[3] / "shared/data/pusht/pusht_cchi_v7_replay.zarr"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--json", action="store_true")
    options = parser.parse_args()
    store = EpisodeStore.open(options.path)
    states, recorded = store.read("state"), store.read("keypoint")
    # Per frame: the largest of its 9 keypoint distances.
    error = np.linalg.norm(keypoints_from_states(states) - recorded, axis=-1).max(axis=-1)
    report = {
        "frames": int(len(error)),
        "median_err_px": float(np.median(error)),
        "p99_err_px": float(np.percentile(error, 99)),
        "share_below_0.1px": float(np.mean(error < 0.1)),
        "frames_at_or_above_0.1px": int(np.sum(error >= 0.1)),
        "max_err_px": float(error.max()),
    }
    if options.json:
        print(json.dumps(report, indent=2))
    else:
        for key, value in report.items():
            print(f"{key:>26}: {value}")


if __name__ == "__main__":
    main()
