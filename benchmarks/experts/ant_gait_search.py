"""How fast a scripted gait moves gymnasium's Ant (v5) in any direction: a random search
over a trotting central pattern generator, the groundwork for a Multimodal Ant expert.

The gait: diagonal leg pairs in antiphase at angular frequency omega; each hip swings by
amplitude A times the projection of the wanted direction (turned into the body's frame by
its yaw) on the leg's tangent, each ankle folds by `lift` during its swing half, around
`ankle` radians; joint targets are tracked by a PD law (kp, kd in action units per radian).
A trial runs `--steps` steps from reset(seed=0) in each of the four axis directions and
scores the slowest of the four speeds along the wanted direction (m/s). Prints each new
best, then one JSON object with the best parameters.

    python benchmarks/experts/ant_gait_search.py [--trials 120] [--steps 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import math

import gymnasium as gym
import numpy as np

LEGS = {1: (0.2, 0.2), 2: (-0.2, 0.2), 3: (-0.2, -0.2), 4: (0.2, -0.2)}  # hip positions
DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


class Gait:
    def __init__(self, env: gym.Env, params: dict[str, float]) -> None:
        self.u, self.p = env.unwrapped, params
        model = self.u.model
        names = [model.joint(model.actuator_trnid[i, 0]).name for i in range(model.nu)]
        self.names = names
        self.qpos = [model.joint(n).qposadr[0] for n in names]
        self.qvel = [model.joint(n).dofadr[0] for n in names]

    def action(self, t: float, direction: np.ndarray) -> np.ndarray:
        data, p = self.u.data, self.p
        w, x, y, z = data.qpos[3:7]
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        c, s = math.cos(yaw), math.sin(yaw)
        body = np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1]])
        targets = {}
        for leg, (px, py) in LEGS.items():
            angle = math.atan2(py, px)
            tangent = np.array([-math.sin(angle), math.cos(angle)])
            phase = p["omega"] * t + (0.0 if leg in (1, 3) else math.pi)
            sign = 1.0 if leg in (1, 4) else -1.0  # legs 2 and 3 fold the other way
            targets[f"hip_{leg}"] = p["A"] * float(tangent @ body) * math.cos(phase)
            targets[f"ankle_{leg}"] = sign * (p["ankle"] + p["lift"] * max(0.0, -math.sin(phase)))
        act = [
            p["kp"] * (targets[n] - data.qpos[q]) - p["kd"] * data.qvel[v]
            for n, q, v in zip(self.names, self.qpos, self.qvel, strict=True)
        ]
        return np.clip(np.asarray(act), -1.0, 1.0)


def speed(env: gym.Env, params: dict[str, float], direction: np.ndarray, steps: int) -> float:
    gait = Gait(env, params)
    env.reset(seed=0)
    data, dt = env.unwrapped.data, env.unwrapped.dt
    start = data.qpos[:2].copy()
    for k in range(steps):
        env.step(gait.action(k * dt, direction))
    return float((data.qpos[:2] - start) @ direction) / (steps * dt)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=120)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    options = parser.parse_args()
    env = gym.make(
        "Ant-v5",
        terminate_when_unhealthy=False,
        exclude_current_positions_from_observation=False,
        max_episode_steps=10**9,
    )
    rng = np.random.default_rng(options.seed)
    best: dict | None = None
    for trial in range(options.trials):
        params = {
            "A": -float(rng.uniform(0.2, 0.9)),
            "lift": float(rng.uniform(0.1, 0.6)),
            "omega": float(rng.uniform(3.0, 16.0)),
            "kp": float(rng.uniform(0.5, 4.0)),
            "kd": float(rng.uniform(0.0, 0.2)),
            "ankle": float(rng.uniform(0.5, 1.1)),
        }
        speeds = [speed(env, params, np.array(d), options.steps) for d in DIRECTIONS]
        if best is None or min(speeds) > best["slowest_m_per_s"]:
            best = {"trial": trial, "slowest_m_per_s": min(speeds), "speeds": speeds, **params}
            print(json.dumps(best), flush=True)
    print(json.dumps({"trials": options.trials, "steps": options.steps, "best": best}))


if __name__ == "__main__":
    main()
