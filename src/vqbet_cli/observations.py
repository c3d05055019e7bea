"""Batches of observations, whichever form an environment gives: one vector per row
(B, O), or named parts {part: (B, ...)} (cameras, state). The few operations the
evaluation and control loops apply to a batch, the same for both forms."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

Batch = np.ndarray | dict[str, np.ndarray]


def stack(rows: Sequence[Any]) -> Batch:
    """One batch of per-environment observations (each a vector or a mapping of parts)."""
    if rows and isinstance(rows[0], Mapping):
        return {name: np.stack([row[name] for row in rows]) for name in rows[0]}
    return np.stack(rows)


def row(batch: Batch, k: int) -> Any:
    """A copy of row `k` (a vector, or a mapping of parts)."""
    if isinstance(batch, dict):
        return {name: value[k].copy() for name, value in batch.items()}
    return batch[k].copy()


def set_row(batch: Batch, k: int, value: Any) -> None:
    """Overwrite row `k` in place."""
    if isinstance(batch, dict):
        for name, part in batch.items():
            part[k] = value[name]
    else:
        batch[k] = value


def take(batch: Batch, rows: Sequence[int]) -> Batch:
    """The batch of the given rows, in their order."""
    if isinstance(batch, dict):
        return {name: value[rows] for name, value in batch.items()}
    return batch[rows]


def batched(obs: Any) -> Batch:
    """One environment's observation as a batch of one row."""
    if isinstance(obs, Mapping):
        return {name: np.asarray(value)[None] for name, value in obs.items()}
    return np.asarray(obs)[None]


def episode_arrays(steps: Sequence[Any]) -> dict[str, np.ndarray]:
    """One episode's observations as episode-store arrays: `obs` (T, O); for named parts
    each part under its name, and `obs` the non-image parts side by side (the store's
    observation key)."""
    if not (steps and isinstance(steps[0], Mapping)):
        return {"obs": np.stack(steps)}
    arrays = {name: np.stack([step[name] for step in steps]) for name in steps[0]}
    vectors = [
        value.reshape(len(value), -1).astype(np.float32)
        for name, value in arrays.items()
        if name not in image_keys(arrays)
    ]
    arrays["obs"] = np.concatenate(vectors, axis=1) if vectors else np.zeros((len(steps), 0))
    return arrays


def image_keys(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """The keys of an episode's arrays that hold camera frames: (T, H, W, 3) uint8."""
    return sorted(
        key
        for key, value in arrays.items()
        if value.dtype == np.uint8 and value.ndim == 4 and value.shape[-1] == 3
    )
