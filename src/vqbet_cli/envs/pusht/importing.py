"""PushT stores in general formats (Diffusion Policy's replay buffers): recognised, and
given the 20-number observation its policies take."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vqbet_cli.data.adapters import ImportAdapter

if TYPE_CHECKING:
    from vqbet_cli.data.store import EpisodeStore


def pusht_observation(episode: dict[str, np.ndarray]) -> np.ndarray:
    """PushT's low-dim observation: 9 keypoints flattened x0, y0, ..., then agent x, y."""
    keypoints = episode["keypoint"].reshape(len(episode["keypoint"]), -1)
    return np.concatenate([keypoints, episode["state"][:, :2]], axis=1).astype(np.float32)


def pusht_parts(episode: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The image task's proprioception: `agent_pos`, the agent's x, y (Diffusion Policy's)."""
    return {"agent_pos": episode["state"][:, :2].astype(np.float32)}


def is_pusht_store(store: EpisodeStore) -> bool:
    keys = set(store.keys)
    return (
        {"keypoint", "state", "action"} <= keys
        and store.array("keypoint").shape[1:] == (9, 2)
        and store.array("state").shape[1:] == (5,)
    )


ADAPTER = ImportAdapter(
    env="pusht",
    fps=10,
    recognises=is_pusht_store,
    observation=pusht_observation,
    parts=pusht_parts,
)
