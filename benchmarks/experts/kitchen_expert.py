"""Success of the scripted Franka Kitchen expert over seeded episodes, and how its task
orders spread.

Episode i resets the environment with seed S+i and makes the expert with
`make_expert(env, np.random.default_rng(S+i), noise)`, as `vqbet data collect` does. An
episode succeeds when its 4 tasks were completed in the order the expert chose. Prints one
JSON object: success rate, steps, how often each of the 7 tasks was chosen and completed,
the number of distinct orders completed and their entropy (bits), and how smooth its actions
are: the mean change of an arm joint's action from one step to the next (actions are in
[-1, 1]; a policy imitates a smooth expert more easily than one whose commands chatter).

    python benchmarks/experts/kitchen_expert.py [--episodes 200] [--seed 0] [--noise 0.0]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from vqbet_cli.envs.kitchen.env import TASKS, KitchenEnv
from vqbet_cli.envs.kitchen.expert import make_expert
from vqbet_cli.stats import entropy_bits


def run_episode(env: KitchenEnv, seed: int, noise: float) -> dict[str, object]:
    obs, info = env.reset(seed=seed)
    expert = make_expert(env, np.random.default_rng(seed), noise)
    expert.reset(obs)
    steps = 0
    previous = None
    change = 0.0
    while True:
        action = expert.act(obs)
        if previous is not None:
            change += float(np.abs(action[:7] - previous[:7]).mean())
        previous = action
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    done = env.completed
    return {
        "chosen": expert.tasks,
        "completed": done,
        "success": bool(info["is_success"]) and done[:4] == expert.tasks,
        "steps": steps,
        "action_change": change / max(1, steps - 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise", type=float, default=0.0)
    options = parser.parse_args()
    env = KitchenEnv()
    start = time.perf_counter()
    results = [run_episode(env, options.seed + i, options.noise) for i in range(options.episodes)]
    wall = time.perf_counter() - start
    successes = [r for r in results if r["success"]]
    orders = Counter(" > ".join(r["completed"][:4]) for r in successes)
    steps = np.array([r["steps"] for r in successes])
    report = {
        "episodes": len(results),
        "seed": options.seed,
        "noise": options.noise,
        "success_rate": len(successes) / len(results),
        "steps_of_successes": {
            "median": float(np.median(steps)),
            "p90": float(np.percentile(steps, 90)),
            "max": int(steps.max()),
        }
        if len(steps)
        else None,
        "tasks_chosen": {t: sum(t in r["chosen"] for r in results) for t in TASKS},
        "tasks_completed": {t: sum(t in r["completed"] for r in results) for t in TASKS},
        "failed_first_at": dict(
            Counter(
                next(t for t in r["chosen"] if t not in r["completed"][:4])
                for r in results
                if not r["success"]
            )
        ),
        "mean_action_change": float(np.mean([r["action_change"] for r in results])),
        "distinct_orders": len(orders),
        "order_entropy_bits": entropy_bits(list(orders.values())),
        "max_order_entropy_bits": float(np.log2(7 * 6 * 5 * 4)),
        "wall_s": round(wall, 1),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
