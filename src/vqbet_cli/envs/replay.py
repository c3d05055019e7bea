"""Replay recorded demonstrations in their environment to check that the physics match."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.errors import DataError, NotAvailableError

Progress = Callable[[int, int], None]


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
            "median_final_coverage": float(np.median(self.final_coverage)),
            "worst_episodes": [{"episode": int(i), "block_err_px": float(err[i])} for i in worst],
            **self.extra,
        }


def _action_key(store: EpisodeStore) -> str:
    keys = store.role("action") if store.is_native else []
    return keys[0] if keys else "action"


def _finite_or_raise(store: EpisodeStore, key: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values).reshape(len(values), -1).all(axis=1)
    if bad.any():
        step = int(np.flatnonzero(bad)[0])
        episode = int(np.searchsorted(store.episode_ends, step, side="right"))
        raise DataError(
            f"{store.path}: data/{key} holds NaN or inf at step {step} (episode {episode}); "
            f"{int(bad.sum())} such steps"
        )


def replay_pusht(store: EpisodeStore, progress: Progress | None = None) -> ReplayReport:
    """Reset each episode to its recorded first state and play its recorded actions.

    The block error compares the pose after actions 0..T-2 with recorded state T-1 (the
    state row t is recorded before action t is applied); coverage is taken after the last
    action.
    """
    from vqbet_cli.envs.pusht import PushTSim, coverage

    action_key = _action_key(store)
    for key, width in (("state", 5), (action_key, 2)):
        if key not in store.keys:
            raise DataError(f"{store.path}: PushT replay needs data/{key} ({width} per step)")
        shape = store.array(key).shape
        if shape[1:] != (width,):
            raise DataError(
                f"{store.path}: data/{key} must have {width} numbers per step, has {shape[1:]}"
            )
    states = store.read("state").astype(np.float64)
    actions = store.read(action_key).astype(np.float64)
    _finite_or_raise(store, "state", states)
    _finite_or_raise(store, action_key, actions)

    errors = np.zeros(store.n_episodes)
    final_cov = np.zeros(store.n_episodes)
    for episode, (start, end) in enumerate(
        zip(store.episode_starts, store.episode_ends, strict=True)
    ):
        sim = PushTSim()
        sim.set_state(states[start])
        for t in range(start, end - 1):
            sim.step(actions[t])
        errors[episode] = float(np.hypot(*(sim.block_pose[:2] - states[end - 1, 2:4])))
        sim.step(actions[end - 1])
        final_cov[episode] = coverage(sim.block_pose)
        if progress:
            progress(episode + 1, store.n_episodes)
    return ReplayReport(env="pusht", block_err_px=errors, final_coverage=final_cov)


def replay_store(store: EpisodeStore, env: str, progress: Progress | None = None) -> ReplayReport:
    """Replay a store in a registered environment that supports replay."""
    from vqbet_cli.envs.registry import get_spec, resolve_target

    spec = get_spec(env)
    if spec.replay is None:
        # The data is fine; what is missing is the check for this environment.
        raise NotAvailableError(f"environment '{env}' has no replay check in this version")
    return resolve_target(spec.replay)(store, progress=progress)
