"""Which Kitchen tasks a policy completes, in which position of its episodes, and how
near it brings the others.

    python benchmarks/diagnostics/kitchen_tasks.py [--policy runs/kitchen] [--episodes 20]
        [--seed 200000]
        [--checkpoint STEP]

Runs the episodes one at a time, episode seed s with the policy's sampling stream s (as
`vqbet eval` keys its rows), and prints one JSON object: completions per task; per
position k (1st, 2nd, ... task done) how often each task came k-th; and per task, in how
many episodes the policy moved the object at least a fifth of the way to its goal
(`started_per_task`: the distance gymnasium-robotics measures, which counts the task done
below 0.3) and the median of the nearest it got (`median_nearest_distance`). A task
started far more often than completed is one the policy begins and cannot finish.
"""

from __future__ import annotations

import argparse
import collections
import json

import numpy as np

from vqbet_cli import load_policy
from vqbet_cli.envs.kitchen.env import N_TASKS, TASKS
from vqbet_cli.envs.kitchen.expert import task_distance
from vqbet_cli.envs.kitchen.metrics import kitchen_metrics
from vqbet_cli.envs.registry import make_env
from vqbet_cli.evaluate.rollouts import Episode

# Moved this share of the way to the goal: the policy took the task on.
STARTED_SHARE = 0.2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="runs/kitchen")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=200000)
    parser.add_argument("--checkpoint", type=int, default=None, help="a run's training step")
    args = parser.parse_args()
    policy = load_policy(args.policy, checkpoint=args.checkpoint)
    env = make_env("kitchen")
    episodes: list[Episode] = []
    by_position: dict[int, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    started: collections.Counter[str] = collections.Counter()
    nearest: dict[str, list[float]] = {t: [] for t in TASKS}
    sim = env.unwrapped
    for seed in range(args.seed, args.seed + args.episodes):
        obs, info = env.reset(seed=seed)
        policy.reset(1, keys=[seed])
        start = {t: task_distance(sim.data, t) for t in TASKS}
        near = dict(start)
        while True:
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            near = {t: min(near[t], task_distance(sim.data, t)) for t in TASKS}
            if terminated or truncated:
                break
        started.update(t for t in TASKS if near[t] <= (1 - STARTED_SHARE) * start[t])
        for t in TASKS:
            nearest[t].append(near[t])
        episodes.append(Episode(seed=seed))
        episodes[-1].record_info(info)
        # Two tasks finishing on the last step can make a fifth; the episode counts four.
        done = [TASKS[i] for i in info["completed"]][:N_TASKS]
        for position, task in enumerate(done, start=1):
            by_position[position][task] += 1
    counted = kitchen_metrics(episodes)  # the same counts as `vqbet eval`
    print(
        json.dumps(
            {
                "policy": args.policy,
                "episodes": args.episodes,
                "tasks_mean": counted["tasks_mean"]["mean"],
                "completions_per_task": counted["task_counts"],
                "by_position": {k: dict(v) for k, v in sorted(by_position.items())},
                "started_per_task": {t: started.get(t, 0) for t in TASKS},
                "median_nearest_distance": {
                    t: round(float(np.median(nearest[t])), 3) for t in TASKS
                },
            }
        )
    )


if __name__ == "__main__":
    main()
