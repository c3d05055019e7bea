"""How many encoder passes a training batch saves by encoding each distinct frame once.

    python benchmarks/diagnostics/frame_reuse.py --data runs/data/pusht.zarr \
        [--batch-size 64] [--obs-window 5] [--batches 2000] [--seed 0]

Draws the batches `vqbet train` draws (the same sampler, all episodes, one window ending at
every step) and counts, per batch, the frames its windows name (batch x window) and the
distinct ones among them (windows overlap, and repeat an episode's first step before it
starts). Prints the mean share of encoder passes saved. Reads only the store's episode
boundaries.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from vqbet_cli.data.demonstrations import BatchSampler, policy_indices, step_windows
from vqbet_cli.data.store import EpisodeStore


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--obs-window", type=int, default=5)
    parser.add_argument("--batches", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    ends = EpisodeStore.open(args.data).episode_ends
    windows = step_windows(ends, np.arange(len(ends)))
    obs_idx, _ = policy_indices(ends, windows, args.obs_window, 1)
    obs_idx_t = torch.from_numpy(obs_idx)
    sampler = BatchSampler(len(windows), args.batch_size, args.seed)
    named = args.batch_size * args.obs_window
    distinct = [len(torch.unique(obs_idx_t[sampler.next()])) for _ in range(args.batches)]
    saved = 1.0 - float(np.mean(distinct)) / named
    print(
        json.dumps(
            {
                "data": args.data,
                "windows": len(windows),
                "batch_size": args.batch_size,
                "obs_window": args.obs_window,
                "batches": args.batches,
                "frames_named_per_batch": named,
                "distinct_frames_per_batch_mean": float(np.mean(distinct)),
                "encoder_passes_saved": round(saved, 4),
            }
        )
    )


if __name__ == "__main__":
    main()
