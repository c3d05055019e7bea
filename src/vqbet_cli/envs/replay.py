"""Replay recorded demonstrations in their environment to check that the physics match."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.errors import DataError, NotAvailableError

Progress = Callable[[int, int], None]

# A replayed episode "matches" its recording when its final block position is this close
# (pixels of the 512-unit world): far below one unit, so only float rounding separates them.
MATCH_TOLERANCE_PX = 0.002


@dataclass
class ReplayReport:
    """How far each replayed episode ends from its recording."""

    env: str
    block_err_px: np.ndarray  # per episode: final block position error
    final_coverage: np.ndarray  # per episode: coverage after the last recorded action
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        err = self.block_err_px
        worst = np.argsort(err)[::-1][:5]
        return {
            "env": self.env,
            "episodes": int(len(err)),
            "median_block_err_px": float(np.median(err)),
            "p95_block_err_px": float(np.percentile(err, 95)),
            "max_block_err_px": float(np.max(err)),
            "matching_tolerance_px": MATCH_TOLERANCE_PX,
            "matching_episodes": int(np.sum(err <= MATCH_TOLERANCE_PX)),
            "median_final_coverage": float(np.median(self.final_coverage)),
            "worst_episodes": [{"episode": int(i), "block_err_px": float(err[i])} for i in worst],
            **self.extra,
        }


def action_key(store: EpisodeStore) -> str:
    keys = store.role("action") if store.is_native else []
    return keys[0] if keys else "action"


def finite_or_raise(store: EpisodeStore, key: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values).reshape(len(values), -1).all(axis=1)
    if bad.any():
        step = int(np.flatnonzero(bad)[0])
        episode = int(np.searchsorted(store.episode_ends, step, side="right"))
        raise DataError(
            f"{store.path}: data/{key} holds NaN or inf at step {step} (episode {episode}); "
            f"{int(bad.sum())} such steps"
        )


def replay_store(store: EpisodeStore, env: str, progress: Progress | None = None) -> ReplayReport:
    """Replay a store in a registered environment that supports replay."""
    from vqbet_cli.envs.registry import get_spec

    spec = get_spec(env)
    if spec.replay is None:
        # The data is fine; what is missing is the check for this environment.
        raise NotAvailableError(f"environment '{env}' has no replay check in this version")
    return spec.replay(store, progress=progress)
