"""Where BlockPush demonstrations leave the pusher: its final position against the target
of the block placed last, beside its distance from where it started.

    python benchmarks/diagnostics/blockpush_final_pusher.py --data STORE

Prints one JSON object over the successful episodes: the median and 10th/90th percentiles of
the final pusher's x and y offset from the last block's target, and the smallest distance
of a final pusher from its start. A commanded goal observation should put the pusher where
these demos' final observations (the training goals) have it.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.blockpush.goals import PUSHER_XY, TARGET_XY


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    args = parser.parse_args()
    store = EpisodeStore.open(args.data)
    obs, starts, ends = store.read("obs"), store.episode_starts, store.episode_ends
    modes, success = store.meta("env_mode"), store.meta("success")
    offsets, from_start = [], []
    for episode in np.flatnonzero(success):
        first_block, first_target = divmod(int(modes[episode]), 2)
        final = obs[ends[episode] - 1]
        target = final[list(TARGET_XY[1 - first_target])]  # the last block's target
        pusher = final[list(PUSHER_XY)]
        offsets.append(pusher - target)
        from_start.append(np.linalg.norm(pusher - obs[starts[episode]][list(PUSHER_XY)]))
    offsets = np.asarray(offsets)

    def spread(values: np.ndarray) -> list[float]:
        return np.percentile(values, [10, 50, 90]).round(4).tolist()

    print(
        json.dumps(
            {
                "data": args.data,
                "episodes": len(offsets),
                "offset_x_p10_p50_p90": spread(offsets[:, 0]),
                "offset_y_p10_p50_p90": spread(offsets[:, 1]),
                "share_ending_near_start": round(float(np.mean(np.asarray(from_start) < 0.1)), 4),
            }
        )
    )


if __name__ == "__main__":
    main()
