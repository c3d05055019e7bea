"""The scripted Multimodal Ant expert: a trotting gait steered toward each goal of an order
drawn uniformly from the 24.

The gait (TrotGait) is a central pattern generator: the diagonal leg pairs (1, 3) and
(2, 4) swing in antiphase at angular frequency `omega`; each hip swings by `amplitude`
times the wanted direction's component along the leg's tangent (the direction turned into
the torso's frame by its yaw, so the gait walks any way without turning), and each ankle
folds by `lift` during its swing half, around `ankle` radians; a PD law (kp, kd in command
units per radian) tracks the joint targets. Its parameters came from a random search,
`python benchmarks/experts/ant_gait_search.py --trials 400 --seed 1` (the fastest slowest
direction of 400: 1.30 m/s over 10 s along the four axes).

The expert acts from the observation alone (qpos, qvel and the goals' positions); its
memory is the step count (the gait's clock) and which goal of its order it is walking to,
which it counts reached by the environment's own rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vqbet_cli.envs.ant.env import (
    ACTUATED_JOINTS,
    GOAL_RADIUS,
    JOINTS,
    N_GOALS,
    NQ,
    ORDERS,
)

# Each hip's position in the torso's frame (ant.xml): leg k's tangent is perpendicular.
HIPS = {1: (0.2, 0.2), 2: (-0.2, 0.2), 3: (-0.2, -0.2), 4: (0.2, -0.2)}
_QPOS = {name: 7 + i for i, name in enumerate(JOINTS)}  # joint angles in the observation
_QVEL = {name: NQ + 6 + i for i, name in enumerate(JOINTS)}


@dataclass(frozen=True)
class GaitParams:
    amplitude: float = -0.4018
    lift: float = 0.1489
    omega: float = 12.632
    kp: float = 2.777
    kd: float = 0.1213
    ankle: float = 0.5204


def yaw_of(obs: np.ndarray) -> float:
    """The torso's heading (rotation about z) from the observation's quaternion."""
    w, x, y, z = (float(v) for v in obs[3:7])
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class TrotGait:
    """Motor commands (8, actuator order) that walk the Ant along a world direction."""

    def __init__(self, params: GaitParams, dt: float) -> None:
        self.params, self.dt = params, dt

    def action(self, obs: np.ndarray, step: int, direction: np.ndarray) -> np.ndarray:
        p, t = self.params, step * self.dt
        yaw = yaw_of(obs)
        c, s = math.cos(yaw), math.sin(yaw)
        body = np.array([c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1]])
        targets = {}
        for leg, (hx, hy) in HIPS.items():
            angle = math.atan2(hy, hx)
            along = -math.sin(angle) * body[0] + math.cos(angle) * body[1]
            phase = p.omega * t + (0.0 if leg in (1, 3) else math.pi)
            fold = 1.0 if leg in (1, 4) else -1.0  # ankles 2 and 3 bend the other way
            targets[f"hip_{leg}"] = p.amplitude * along * math.cos(phase)
            targets[f"ankle_{leg}"] = fold * (p.ankle + p.lift * max(0.0, -math.sin(phase)))
        command = [
            p.kp * (targets[j] - float(obs[_QPOS[j]])) - p.kd * float(obs[_QVEL[j]])
            for j in ACTUATED_JOINTS
        ]
        return np.clip(np.asarray(command), -1.0, 1.0)


class AntExpert:
    """Walks to the goals of `ORDERS[mode]` in turn, then stands."""

    def __init__(
        self,
        mode: int,
        rng: np.random.Generator,
        noise: float = 0.0,
        params: GaitParams | None = None,
        dt: float = 0.05,
    ) -> None:
        self.mode = int(mode)
        self.order = ORDERS[self.mode]
        self.rng, self.noise = rng, float(noise)
        self.gait = TrotGait(params or GaitParams(), dt)
        self.stage, self.step = 0, 0

    def reset(self, obs: np.ndarray) -> None:
        self.stage, self.step = 0, 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        goals = obs[-2 * N_GOALS :].reshape(N_GOALS, 2)
        while self.stage < N_GOALS:
            offset = goals[self.order[self.stage]] - obs[:2]
            if float(np.hypot(*offset)) > GOAL_RADIUS:
                break
            self.stage += 1
        if self.stage >= N_GOALS:
            move = np.zeros(len(ACTUATED_JOINTS))
        else:
            move = self.gait.action(obs, self.step, offset / float(np.hypot(*offset)))
        self.step += 1
        self.clean_action = move.astype(np.float32)
        if self.noise > 0:
            move = move + self.rng.normal(0.0, self.noise, size=move.shape)
        return np.clip(move, -1.0, 1.0).astype(np.float32)


def make_expert(env: Any, rng: np.random.Generator, noise: float = 0.0) -> AntExpert:
    """Choose the order uniformly with `rng`, and return an expert for it (with its own
    generator seeded from `rng`, so its noise is not the scene's draws)."""
    mode = int(rng.integers(len(ORDERS)))
    seeded = np.random.default_rng(int(rng.integers(2**63)))
    return AntExpert(mode, seeded, noise, dt=env.unwrapped.dt)
