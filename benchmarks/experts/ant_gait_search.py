"""How fast the Multimodal Ant expert's trotting gait (vqbet_cli.envs.ant.expert.TrotGait)
moves the Ant in any direction: a random search over its parameters, the way the expert's
defaults (GaitParams) were chosen.

A trial runs `--steps` steps from the arena's reset(seed=0) in each of the four axis
directions and scores the slowest of the four speeds along the wanted direction (m/s).
Prints each new best, then one JSON object with the best parameters.

    python benchmarks/experts/ant_gait_search.py [--trials 400] [--steps 200] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

import numpy as np

from vqbet_cli.envs.ant.env import AntArenaEnv
from vqbet_cli.envs.ant.expert import GaitParams, TrotGait

DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def speed(env: AntArenaEnv, params: GaitParams, direction: np.ndarray, steps: int) -> float:
    gait = TrotGait(params, env.dt)
    obs, _ = env.reset(seed=0)
    start = obs[:2].copy()
    for k in range(steps):
        obs, *_ = env.step(gait.action(obs, k, direction))
    return float((obs[:2] - start) @ direction) / (steps * env.dt)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=400)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    options = parser.parse_args()
    env = AntArenaEnv(max_steps=10**9)
    rng = np.random.default_rng(options.seed)
    best: dict | None = None
    for trial in range(options.trials):
        params = GaitParams(
            amplitude=-float(rng.uniform(0.2, 0.9)),
            lift=float(rng.uniform(0.1, 0.6)),
            omega=float(rng.uniform(3.0, 16.0)),
            kp=float(rng.uniform(0.5, 4.0)),
            kd=float(rng.uniform(0.0, 0.2)),
            ankle=float(rng.uniform(0.5, 1.1)),
        )
        speeds = [speed(env, params, np.array(d), options.steps) for d in DIRECTIONS]
        if best is None or min(speeds) > best["slowest_m_per_s"]:
            best = {"trial": trial, "slowest_m_per_s": min(speeds), "speeds": speeds,
                    **asdict(params)}  # fmt: skip
            print(json.dumps(best), flush=True)
    print(json.dumps({"trials": options.trials, "steps": options.steps, "best": best}))


if __name__ == "__main__":
    main()
