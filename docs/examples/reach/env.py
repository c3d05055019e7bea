"""Reach: a point in the unit square moves to one of two goals; either one is a success.

The smallest environment with two modes, for docs/adding-an-environment.md. Observation:
the point's position (x, y); action: its velocity for one step, at most 0.05 per axis.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

GOALS = np.array([[0.2, 0.8], [0.8, 0.8]])
GOAL_NAMES = ("left", "right")
GOAL_RADIUS = 0.05
MAX_SPEED = 0.05


class ReachEnv(gym.Env):
    metadata = {"render_modes": [], "render_fps": 10}

    def __init__(self, max_steps: int = 40) -> None:
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-MAX_SPEED, MAX_SPEED, shape=(2,), dtype=np.float32)
        self.max_steps = max_steps
        self.position = np.zeros(2)
        self.steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.position = np.array([0.5, 0.1]) + self.np_random.uniform(-0.05, 0.05, 2)
        self.steps = 0
        return self._obs(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        move = np.clip(np.asarray(action, dtype=np.float64), -MAX_SPEED, MAX_SPEED)
        self.position = np.clip(self.position + move, 0.0, 1.0)
        self.steps += 1
        info = self._info()
        return (
            self._obs(),
            float(info["is_success"]),
            info["is_success"],
            self.steps >= self.max_steps,
            info,
        )

    def _obs(self) -> np.ndarray:
        return self.position.astype(np.float32)

    def _info(self) -> dict[str, Any]:
        distances = np.linalg.norm(GOALS - self.position, axis=1)
        reached = int(np.argmin(distances)) if distances.min() <= GOAL_RADIUS else -1
        return {
            "is_success": reached >= 0,
            "goal": reached,
            "closeness": float(1.0 - min(1.0, distances.min())),
        }
