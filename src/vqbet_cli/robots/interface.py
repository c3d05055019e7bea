"""What every robot driver offers the control loop, and the check that a policy fits it.

A driver turns one robot (real or simulated) into: an observation specification, timestamped
observations, and `send_action`, which passes every command through the safety limits
first and sends nothing while the runstop is engaged. Used as a context manager, a robot
connects on entry and is stopped, then disconnected, on any exit (errors and Ctrl-C too).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vqbet_cli.errors import RobotError, UsageError, VqbetError
from vqbet_cli.robots.safety import SafetyLimiter

# The observation key a state-based policy reads: a flat vector of the robot's state.
STATE_KEY = "state"


@dataclass(frozen=True)
class RobotSpec:
    """What a robot observes and accepts."""

    name: str
    observation: dict[str, tuple[int, ...]]  # named arrays and their shapes
    action_dim: int
    action_names: tuple[str, ...] = ()
    env: str | None = None  # the registered environment it stands for (simulated robots)
    cameras: dict[str, tuple[int, int, int]] = field(default_factory=dict)  # (H, W, 3)

    @property
    def state_dim(self) -> int:
        shape = self.observation.get(STATE_KEY)
        if shape is None or len(shape) != 1:
            raise RobotError(f"robot '{self.name}' offers no flat '{STATE_KEY}' observation")
        return int(shape[0])


@dataclass
class Observation:
    """One reading of the robot: named arrays, camera frames and when it was taken."""

    values: dict[str, np.ndarray]
    timestamp: float  # time.monotonic() seconds at capture
    frames: dict[str, np.ndarray] = field(default_factory=dict)
    stale: bool = False  # True when the driver repeated an earlier reading (a dropped frame)

    @property
    def state(self) -> np.ndarray:
        """The flat state; for a robot observed as named parts, its non-image parts
        concatenated in order (what a recording stores as `obs`)."""
        if STATE_KEY in self.values:
            return self.values[STATE_KEY]
        parts = [
            np.asarray(v, dtype=np.float32).reshape(-1)
            for v in self.values.values()
            if np.asarray(v).dtype != np.uint8
        ]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.float32)


def policy_input(obs: Observation, policy: Any) -> Any:
    """What the policy reads of a reading: its named parts (cameras and state parts, for a
    policy over parts), else the flat state."""
    if getattr(policy, "encoder", None) is not None:
        return obs.values
    return obs.state


def _part_problems(spec: RobotSpec, encoder: Any) -> list[str]:
    """How a robot's named observation fails a policy over parts (cameras, state)."""
    problems = []
    missing = [name for name in encoder.part_names if name not in spec.observation]
    if missing:
        problems.append(
            f"the policy reads {', '.join(missing)}, which the robot does not observe "
            f"(it has: {', '.join(spec.observation) or 'none'})"
        )
        return problems
    height, width = encoder.images.config.image_size
    for camera in encoder.cameras:
        if tuple(spec.observation[camera]) != (height, width, 3):
            problems.append(
                f"camera '{camera}' gives {spec.observation[camera]} frames, the policy "
                f"takes ({height}, {width}, 3)"
            )
    state = sum(int(np.prod(spec.observation[key])) for key in encoder.state_keys)
    if state != encoder.state_dim:
        problems.append(
            f"the policy reads {encoder.state_dim} state numbers ({', '.join(encoder.state_keys)})"
            f", the robot gives {state}"
        )
    return problems


def check_policy_fits(spec: RobotSpec, policy: Any) -> None:
    """Refuse, before anything moves, a policy whose shapes or environment differ."""
    problems = []
    encoder = getattr(policy, "encoder", None)
    if encoder is not None:
        problems += _part_problems(spec, encoder)
    elif STATE_KEY not in spec.observation:
        problems.append(
            f"the policy reads {policy.obs_dim} observation numbers, the robot gives named "
            f"parts ({', '.join(spec.observation)})"
        )
    elif spec.state_dim != policy.obs_dim:
        problems.append(
            f"the policy reads {policy.obs_dim} observation numbers, "
            f"the robot gives {spec.state_dim}"
        )
    if spec.action_dim != policy.action_dim:
        problems.append(
            f"the policy writes {policy.action_dim} action numbers, "
            f"the robot takes {spec.action_dim}"
        )
    trained_on = getattr(policy, "env", None)
    if spec.env is not None and trained_on is not None and trained_on != spec.env:
        problems.append(f"the policy was trained on '{trained_on}', the robot is '{spec.env}'")
    if problems:
        raise UsageError(f"policy does not fit robot '{spec.name}': {'; '.join(problems)}")


class Robot(ABC):
    """Base class of the drivers. Subclasses implement the underscored methods."""

    def __init__(self, limiter: SafetyLimiter) -> None:
        self.limiter = limiter
        self.connected = False
        self.runstop_blocks = 0  # commands refused because the runstop was engaged

    # ----- what the driver provides -----------------------------------------------
    @property
    @abstractmethod
    def spec(self) -> RobotSpec: ...

    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _read(self) -> Observation: ...

    @abstractmethod
    def _send(self, action: np.ndarray) -> None: ...

    @abstractmethod
    def _stop(self) -> None: ...

    def _disconnect(self) -> None:
        return None

    def runstopped(self) -> bool:
        """True while the robot's runstop is engaged (no command may be sent)."""
        return False

    def _driver_limits(self, action: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Limits only the driver knows (joint ranges from the current state)."""
        return action, []

    # ----- episodes (simulated robots reset; hardware just carries on) ----------------
    def begin_episode(self, seed: int, goal: Mapping[str, Any] | None = None) -> None:
        """Start an episode; `seed` names it (simulated robots reset their scene with it);
        `goal`: a commanded goal's command (simulated robots reset their scene for it; a
        real robot's goal is only what its policy is given)."""
        self.limiter.reset()

    def episode_done(self) -> bool:
        return False

    def episode_info(self) -> dict[str, Any]:
        return {}

    # ----- the public interface ----------------------------------------------------
    def connect(self) -> None:
        if not self.connected:
            self._connect()
            self.connected = True

    def disconnect(self) -> None:
        if self.connected:
            self.connected = False
            self._disconnect()

    def get_observation(self) -> Observation:
        self._require_connected()
        with self._driver_call("reading the robot"):
            return self._read()

    def limit(self, action: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """The action after every limit, and the names of the limits that changed it."""
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (self.spec.action_dim,):
            raise UsageError(
                f"robot '{self.spec.name}' takes {self.spec.action_dim} action numbers, "
                f"got {action.shape[0]}"
            )
        if not np.isfinite(action).all():
            raise RobotError("the policy produced a non-finite action; the robot was stopped")
        limited, hits = self.limiter.apply(action)
        limited, driver_hits = self._driver_limits(limited)
        return limited, hits + driver_hits

    def send_action(self, action: np.ndarray) -> tuple[np.ndarray | None, list[str]]:
        """Limit and send one command. Returns the action actually applied (None when the
        runstop blocked it) and the limits that changed it."""
        self._require_connected()
        limited, hits = self.limit(action)
        # Read the runstop right before the command: it may have been pressed meanwhile.
        if self.runstopped():
            self.runstop_blocks += 1
            return None, hits
        with self._driver_call("sending a command"):
            self._send(limited)
        self.limiter.commit(limited)
        return limited, hits

    def stop(self) -> None:
        """Stop all motion now (safe to call at any time, from any thread, repeatedly)."""
        if self.connected:
            self._stop()

    @contextmanager
    def _driver_call(self, doing: str) -> Iterator[None]:
        """A driver's own exception becomes a RobotError that says what was being done."""
        try:
            yield
        except VqbetError:
            raise
        except Exception as exc:
            raise RobotError(
                f"robot '{self.spec.name}': the driver failed while {doing}:"
                f" {type(exc).__name__}: {exc}"
            ) from exc

    def _require_connected(self) -> None:
        if not self.connected:
            raise RobotError(f"robot '{self.spec.name}' is not connected")

    def __enter__(self) -> Robot:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            self.disconnect()


def now() -> float:
    """The clock of observations and the control loop."""
    return time.monotonic()
