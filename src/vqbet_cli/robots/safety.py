"""Per-step safety limits on robot commands, and the robot config file that sets them.

Every command passes, in this order: the per-step cap on relative commands (`max_step`:
|a_i| <= m_i, e.g. at most 2 cm of end-effector translation per step), the rate cap between
consecutive commands (`max_delta`: |a_i - a_prev_i| <= d_i, a velocity cap of d_i * hz for
absolute targets), then absolute bounds (`low`/`high`: joint or workspace limits). Each
limit that changes a command is reported by name, for the deployment summary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.errors import UsageError

LIMIT_KINDS = ("max_step", "max_delta", "low", "high")


@dataclass
class SafetyLimits:
    """Limits per action dimension; a scalar applies to every dimension, None disables."""

    max_step: list[float] | float | None = None
    max_delta: list[float] | float | None = None
    low: list[float] | float | None = None
    high: list[float] | float | None = None


@dataclass
class RobotConfig:
    """A robot config file: the limits, and options for the driver."""

    limits: SafetyLimits = field(default_factory=SafetyLimits)
    driver: dict[str, Any] = field(default_factory=dict)


def load_robot_config(path: Path | None) -> RobotConfig:
    """Read a robot config (YAML with `limits:` and `driver:`); None gives the defaults."""
    if path is None:
        return RobotConfig()
    from vqbet_cli.config import load_yaml

    data = load_yaml(Path(path))
    unknown = set(data) - {"limits", "driver"}
    if unknown:
        raise UsageError(f"{path}: unknown sections {sorted(unknown)} (known: limits, driver)")
    limits = data.get("limits") or {}
    bad = set(limits) - set(LIMIT_KINDS)
    if bad:
        raise UsageError(f"{path}: unknown limits {sorted(bad)} (known: {', '.join(LIMIT_KINDS)})")
    return RobotConfig(limits=SafetyLimits(**limits), driver=dict(data.get("driver") or {}))


def _vector(value: Any, dim: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    raw = np.asarray(value, dtype=np.float64)
    if raw.ndim > 1 or (raw.ndim == 1 and raw.size != dim):
        raise UsageError(f"limit '{name}' needs 1 or {dim} numbers, got {raw.size}")
    vec = np.broadcast_to(raw, (dim,)).copy()
    if np.isnan(vec).any():
        raise UsageError(f"limit '{name}' holds NaN")
    return vec


class SafetyLimiter:
    """Applies `SafetyLimits` to commands of `action_dim` numbers and counts activations."""

    def __init__(
        self, limits: SafetyLimits, action_dim: int, action_names: tuple[str, ...] = ()
    ) -> None:
        self.action_dim = action_dim
        self.names = action_names or tuple(str(i) for i in range(action_dim))
        self.max_step = _vector(limits.max_step, action_dim, "max_step")
        self.max_delta = _vector(limits.max_delta, action_dim, "max_delta")
        self.low = _vector(limits.low, action_dim, "low")
        self.high = _vector(limits.high, action_dim, "high")
        for name, vec in (("max_step", self.max_step), ("max_delta", self.max_delta)):
            if vec is not None and (vec < 0).any():
                raise UsageError(f"limit '{name}' must be >= 0")
        if self.low is not None and self.high is not None and (self.low > self.high).any():
            raise UsageError("limit 'low' exceeds 'high'")
        self.previous: np.ndarray | None = None

    def reset(self) -> None:
        """A new episode: the rate cap starts afresh."""
        self.previous = None

    def apply(self, action: np.ndarray) -> tuple[np.ndarray, list[str]]:
        out = np.asarray(action, dtype=np.float64).copy()
        hits: list[str] = []
        if self.max_step is not None:
            out = self._clip(out, -self.max_step, self.max_step, "max_step", hits)
        if self.max_delta is not None and self.previous is not None:
            out = self._clip(
                out,
                self.previous - self.max_delta,
                self.previous + self.max_delta,
                "max_delta",
                hits,
            )
        if self.low is not None:
            out = self._clip(out, self.low, None, "low", hits)
        if self.high is not None:
            out = self._clip(out, None, self.high, "high", hits)
        return out, hits

    def commit(self, applied: np.ndarray) -> None:
        """The command that was sent: the next rate cap is measured from it."""
        self.previous = np.asarray(applied, dtype=np.float64).copy()

    def _clip(
        self,
        value: np.ndarray,
        low: np.ndarray | None,
        high: np.ndarray | None,
        kind: str,
        hits: list[str],
    ) -> np.ndarray:
        clipped = np.clip(value, low, high)
        for i in np.flatnonzero(clipped != value):
            hits.append(f"{kind}:{self.names[i]}")
        return clipped
