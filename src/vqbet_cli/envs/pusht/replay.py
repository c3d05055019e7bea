"""Replay the PushT human demos' recorded actions and compare with their recorded states."""

from __future__ import annotations

import numpy as np

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.replay import Progress, ReplayReport, action_key, finite_or_raise
from vqbet_cli.errors import DataError


def replay_pusht(store: EpisodeStore, progress: Progress | None = None) -> ReplayReport:
    """Reset each episode to its recorded first state and play its recorded actions.

    The block error compares the pose after actions 0..T-2 with recorded state T-1 (the
    state row t is recorded before action t is applied); coverage is taken after the last
    action.
    """
    from vqbet_cli.envs.pusht.env import PushTSim, coverage

    actions_key = action_key(store)
    for key, width in (("state", 5), (actions_key, 2)):
        if key not in store.keys:
            raise DataError(f"{store.path}: PushT replay needs data/{key} ({width} per step)")
        shape = store.array(key).shape
        if shape[1:] != (width,):
            raise DataError(
                f"{store.path}: data/{key} must have {width} numbers per step, has {shape[1:]}"
            )
    states = store.read("state").astype(np.float64)
    actions = store.read(actions_key).astype(np.float64)
    finite_or_raise(store, "state", states)
    finite_or_raise(store, actions_key, actions)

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
