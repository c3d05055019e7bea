"""How closely a policy reproduces the demonstrations' actions when shown their
observations (teacher forcing: each step's recorded observation through `act()`, in order).

    python benchmarks/diagnostics/demo_action_error.py --policy RUN_OR_ZOO --data STORE
        [--checkpoint STEP] [--episodes 10] [--first 0]

Prints one JSON object: the mean distance (environment units) of the policy's action from
the recorded one, beside two references that use no observation: holding the previous
recorded action, and the episode's mean action. A policy that has learnt to read its
observations lands well below both; one that has not, near or above them. Policies over
cameras are given the store's frames and state parts under their own names.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from vqbet_cli import load_policy
from vqbet_cli.data.store import EpisodeStore


def _observations(policy, arrays: dict, step: int):
    if policy.encoder is None:
        return arrays["obs"][step]
    parts = (*policy.encoder.cameras, *policy.encoder.state_keys)
    return {key: arrays[key][step] for key in parts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--first", type=int, default=0)
    args = parser.parse_args()
    checkpoint = int(args.checkpoint) if (args.checkpoint or "").isdigit() else args.checkpoint
    policy = load_policy(args.policy, checkpoint=checkpoint)
    store = EpisodeStore.open(args.data)
    errors, held, mean = [], [], []
    for episode in range(args.first, args.first + args.episodes):
        arrays = store.episode(episode)
        actions = np.asarray(arrays["action"], dtype=np.float64)
        policy.reset(1)
        predicted = np.stack(
            [policy.act(_observations(policy, arrays, t)) for t in range(len(actions))]
        )
        errors.append(np.linalg.norm(predicted - actions, axis=1).mean())
        held.append(np.linalg.norm(actions[1:] - actions[:-1], axis=1).mean())
        mean.append(np.linalg.norm(actions - actions.mean(axis=0), axis=1).mean())
    print(
        json.dumps(
            {
                "policy": args.policy,
                "checkpoint": args.checkpoint,
                "episodes": args.episodes,
                "policy_error": float(np.mean(errors)),
                "previous_action_error": float(np.mean(held)),
                "episode_mean_error": float(np.mean(mean)),
            }
        )
    )


if __name__ == "__main__":
    main()
