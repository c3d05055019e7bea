"""Reach's scripted expert: it picks one goal at random and heads for it, a little noisily."""

from __future__ import annotations

import numpy as np

from .env import GOALS, MAX_SPEED, ReachEnv


class ReachExpert:
    def __init__(self, rng: np.random.Generator, noise: float) -> None:
        self.rng = rng
        self.noise = noise
        self.mode = int(rng.integers(len(GOALS)))  # stored with the episode as meta/mode

    def reset(self, obs: np.ndarray) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        heading = GOALS[self.mode] - np.asarray(obs, dtype=np.float64)
        step = heading * min(1.0, MAX_SPEED / max(np.abs(heading).max(), 1e-9))
        return step + self.rng.normal(0.0, self.noise, 2)


def make_expert(env: ReachEnv, rng: np.random.Generator, noise: float = 0.0) -> ReachExpert:
    return ReachExpert(rng, noise)
