"""Whether a VQ-BeT policy's codes at an episode's first step are ones the demos used there.

    python benchmarks/diagnostics/first_step_codes.py --policy runs/kitchen \
        --data runs/data/kitchen-n002.zarr
        [--samples 20] [--seed 0] [--checkpoint STEP]

Meant for tasks whose episodes start from the same state (Kitchen's home posture), where the
first action already names the episode's mode. Each episode's first window (its first
observation, repeated as `Policy` pads it) is given to the policy `--samples` times with
fresh uniforms; every sampled code combination is compared with the set of combinations
the tokenizer gives the demos' first actions (chunks). Independent code heads sample each
layer on its own, so they can pair one mode's primary code with another's secondary code:
a share well below 1 means the first actions mix modes. Prints one JSON object: that share,
and the demos' and the policy's frequency of each combination.
"""

from __future__ import annotations

import argparse
import collections
import json

import numpy as np
import torch

from vqbet_cli import load_policy
from vqbet_cli.data.demonstrations import chunk_indices, load_demonstrations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--samples", type=int, default=20, help="draws per episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoint", type=int, default=None, help="a run's training step")
    args = parser.parse_args()
    policy = load_policy(args.policy, checkpoint=args.checkpoint)
    model = policy.model.float()
    if not hasattr(model, "tokenizer"):
        raise SystemExit(f"{args.policy}: not a VQ-BeT policy (no action codes)")
    demos = load_demonstrations(args.data)
    starts = demos.episode_starts
    first = np.stack([np.arange(len(starts)), np.zeros(len(starts), dtype=np.int64)], axis=1)
    chunks = torch.from_numpy(demos.actions[chunk_indices(demos.episode_ends, first, model.chunk)])
    with torch.no_grad():
        data_codes = model.tokenizer.encode(chunks).numpy()
    data_combos = collections.Counter(map(tuple, data_codes.tolist()))
    windows = np.repeat(demos.obs[starts][:, None], model.cfg.obs_window, axis=1)
    obs = torch.from_numpy(windows).repeat_interleave(args.samples, dim=0)
    generator = torch.Generator().manual_seed(args.seed)
    uniforms = torch.rand(len(obs), model.random_numbers, generator=generator)
    with torch.no_grad():
        _, codes = model.predict(obs, uniforms=uniforms)
    sampled = collections.Counter(map(tuple, codes.numpy().tolist()))
    share = sum(n for combo, n in sampled.items() if combo in data_combos) / len(obs)

    def frequencies(counter: collections.Counter[tuple[int, ...]], total: int) -> dict[str, float]:
        return {
            ",".join(map(str, combo)): round(n / total, 4) for combo, n in counter.most_common()
        }

    print(
        json.dumps(
            {
                "policy": args.policy,
                "checkpoint": args.checkpoint,
                "data": args.data,
                "episodes": len(starts),
                "draws": len(obs),
                "autoregressive": bool(model.cfg.autoregressive),
                "share_in_demo_combinations": round(share, 4),
                "demo_combinations": frequencies(data_combos, len(starts)),
                "policy_combinations": frequencies(sampled, len(obs)),
            }
        )
    )


if __name__ == "__main__":
    main()
