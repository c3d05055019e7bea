"""Test doubles for the control loop: a robot and policies that need no hardware or model."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vqbet_cli.robots.interface import STATE_KEY, Observation, Robot, RobotSpec, now
from vqbet_cli.robots.safety import SafetyLimiter, SafetyLimits


class FakeRobot(Robot):
    """A point that jumps to each commanded position; `events` logs what happened in order."""

    def __init__(self, limits: SafetyLimits | None = None, episode_steps: int = 1000) -> None:
        super().__init__(SafetyLimiter(limits or SafetyLimits(), 2))
        self.position = np.zeros(2)
        self.events: list[str] = []
        self.sent: list[np.ndarray] = []
        self.runstop = False
        self.episode_steps = episode_steps
        self._steps = 0

    @property
    def spec(self) -> RobotSpec:
        return RobotSpec(name="fake", observation={STATE_KEY: (2,)}, action_dim=2)

    def _connect(self) -> None:
        self.events.append("connect")

    def _disconnect(self) -> None:
        self.events.append("disconnect")

    def begin_episode(self, seed: int, goal: object = None) -> None:
        super().begin_episode(seed)
        self._steps = 0

    def _read(self) -> Observation:
        return Observation({STATE_KEY: self.position.astype(np.float32)}, now())

    def _send(self, action: np.ndarray) -> None:
        self.position = action.copy()
        self.sent.append(action.copy())
        self._steps += 1
        self.events.append("send")

    def _stop(self) -> None:
        self.events.append("stop")

    def runstopped(self) -> bool:
        return self.runstop

    def episode_done(self) -> bool:
        return self._steps >= self.episode_steps


class FakePolicy:
    """Answers `action_at(call)` for the call-th prediction of an episode (warm-up excluded)."""

    obs_dim = 2
    action_dim = 2
    env = None

    def __init__(self, action_at: Callable[[int], Sequence[float]] | None = None) -> None:
        self.action_at = action_at or (lambda i: (float(i), -float(i)))
        self.calls = 0
        self.keys: list[int] = []

    def reset(self, batch_size: int = 1, keys: Sequence[int] | None = None) -> None:
        self.calls = 0
        if keys is not None:
            self.keys.extend(int(k) for k in keys)

    def act(self, obs: np.ndarray) -> np.ndarray:
        action = np.asarray(self.action_at(self.calls), dtype=np.float64)
        self.calls += 1
        return action


class SlowPolicy(FakePolicy):
    """Takes `delay_at(call)` seconds for a prediction: deadline misses and stalls."""

    def __init__(
        self, delay_at: Callable[[int], float], on_call: Callable[[int], Any] | None = None
    ):
        super().__init__()
        self.delay_at = delay_at
        self.on_call = on_call

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.keys:  # warm-up calls (before the first episode) are never slow
            time.sleep(self.delay_at(self.calls))
            if self.on_call is not None:
                self.on_call(self.calls)
        return super().act(obs)
