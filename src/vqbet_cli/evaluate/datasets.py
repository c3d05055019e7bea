"""The training data's side of an evaluation: its outcome labels and some trajectories.

`vqbet eval` puts the data's outcome distribution beside the policy's, so a user sees
whether the policy covers the modes of its demonstrations.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vqbet_cli.data.demonstrations import role_key
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.registry import get_spec
from vqbet_cli.evaluate.plots import Trajectory

# Trajectories of the data drawn in the data-vs-policy plot (evenly spread over the store).
PLOTTED_EPISODES = 50


@dataclass
class DataSide:
    path: str
    fingerprint: str
    labels: list[str | None]  # one per episode of the store
    trajectories: list[Trajectory]


def read_data_side(path: Path, env_name: str, plotted: int = PLOTTED_EPISODES) -> DataSide:
    """Every episode's outcome label and `plotted` episodes' observations of a store."""
    spec = get_spec(env_name)
    store = EpisodeStore.open(path)
    label_of = spec.data_outcome if spec.data_outcome else None
    obs_key = role_key(store, "obs", "obs")
    # Whole arrays in one read each: per-episode reads cost a metadata lookup apiece.
    obs = store.read(obs_key).astype(np.float32)
    obs = obs.reshape(len(obs), -1)
    state = store.read("state") if "state" in store.keys else None
    metas = {name: store.meta(name) for name in store.meta_keys}
    starts, ends = store.episode_starts, store.episode_ends
    n = store.n_episodes
    spread = np.linspace(0, n - 1, min(plotted, n)).round().astype(int) if n else []
    chosen = {int(i) for i in spread}
    labels: list[str | None] = []
    trajectories: list[Trajectory] = []
    for index in range(n):
        rows = slice(int(starts[index]), int(ends[index]))
        meta = {name: values[index] for name, values in metas.items()}
        arrays = {"obs": obs[rows]}
        if state is not None:
            arrays["state"] = state[rows]
        label = label_of(arrays, meta) if label_of else None
        labels.append(label)
        if index in chosen:
            trajectories.append(Trajectory(obs[rows], label))
    return DataSide(str(path), store.fingerprint(), labels, trajectories)
