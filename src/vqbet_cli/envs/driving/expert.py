"""The driving expert: the ego's route to its mission's exit, at the speeds highway-env's IDM
gives (it brakes for the car ahead and yields where the road's priorities say so), planned
3 s ahead every step (`DrivingEnv.expert_plan`). With `noise` > 0, that share of ACC_MAX is
the standard deviation of a Gaussian added to the planned acceleration, so demos differ in
how briskly they drive; the mission (the data's modes) is drawn by the environment."""

from __future__ import annotations

from typing import Any

import numpy as np

from vqbet_cli.envs.driving.env import ACC_MAX


class DrivingExpert:
    def __init__(self, env: Any, rng: np.random.Generator, noise: float = 0.0) -> None:
        self.env = env
        self.rng, self.noise = rng, float(noise)
        self.mode = -1

    def reset(self, obs: np.ndarray) -> None:
        self.mode = int(self.env.mission)

    def act(self, obs: np.ndarray) -> np.ndarray:
        # The noise-free plan too, for `data collect --record-clean` (demos of recovery).
        self.clean_action = self.env.expert_plan()
        if self.noise <= 0:
            return self.clean_action
        shake = float(self.rng.normal(0.0, self.noise * ACC_MAX))
        return self.env.expert_plan(acceleration_noise=shake)


def make_expert(env: Any, rng: np.random.Generator, noise: float = 0.0) -> DrivingExpert:
    return DrivingExpert(env.unwrapped, np.random.default_rng(int(rng.integers(2**63))), noise)
