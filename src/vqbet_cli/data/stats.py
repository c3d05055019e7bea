"""Per-key statistics, computed chunk by chunk so that large image arrays fit in memory."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vqbet_cli.data.store import EpisodeStore, iter_row_blocks

# Keys with at most this many numbers per step also get per-dimension statistics.
MAX_PER_DIM = 64


@dataclass
class KeyStats:
    """Statistics of one key over all steps: overall and, for small vectors, per dimension."""

    key: str
    shape: tuple[int, ...]  # per step
    dtype: str
    count: int  # number of values (steps x values per step)
    min: float
    max: float
    mean: float
    std: float
    nonfinite: int
    dim_min: np.ndarray | None = None
    dim_max: np.ndarray | None = None
    dim_mean: np.ndarray | None = None
    dim_std: np.ndarray | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "shape": list(self.shape),
            "dtype": self.dtype,
            "min": self.min,
            "max": self.max,
            "mean": self.mean,
            "std": self.std,
            "nonfinite": self.nonfinite,
        }
        if self.dim_mean is not None:
            for name in ("dim_min", "dim_max", "dim_mean", "dim_std"):
                out[name] = np.asarray(getattr(self, name)).tolist()
        return out


class _Running:
    """Chan et al.'s pairwise update of count, mean and M2: stable over many blocks."""

    def __init__(self, width: int) -> None:
        self.n = 0
        self.mean = np.zeros(width)
        self.m2 = np.zeros(width)
        self.min = np.full(width, np.inf)
        self.max = np.full(width, -np.inf)

    def add(self, block: np.ndarray) -> None:
        n_b = block.shape[0]
        if n_b == 0:
            return
        mean_b = block.mean(axis=0)
        m2_b = ((block - mean_b) ** 2).sum(axis=0)
        total = self.n + n_b
        delta = mean_b - self.mean
        self.mean = self.mean + delta * (n_b / total)
        self.m2 = self.m2 + m2_b + delta**2 * (self.n * n_b / total)
        self.n = total
        self.min = np.minimum(self.min, block.min(axis=0))
        self.max = np.maximum(self.max, block.max(axis=0))


def key_stats(
    store: EpisodeStore, key: str, progress: Callable[[int], None] | None = None
) -> KeyStats:
    """Statistics of `data/<key>`, ignoring non-finite values (counted separately)."""
    arr = store.array(key)
    per_step = tuple(int(s) for s in arr.shape[1:])
    width = int(np.prod(per_step, dtype=np.int64)) if per_step else 1
    per_dim = len(per_step) <= 1 and width <= MAX_PER_DIM
    dims = _Running(width if per_dim else 1)
    nonfinite = 0
    for _, block in iter_row_blocks(arr):
        values = block.reshape(block.shape[0], width).astype(np.float64)
        finite = np.isfinite(values)
        if not finite.all():
            nonfinite += int((~finite).sum())
            values = values[finite.all(axis=1)]
        dims.add(values if per_dim else values.reshape(-1, 1))
        if progress:
            progress(block.shape[0])
    if per_dim and dims.n:
        # Overall figures from the per-dimension ones (equal counts per dimension).
        overall_mean = float(dims.mean.mean())
        overall_var = float(
            (dims.m2.sum() + dims.n * ((dims.mean - overall_mean) ** 2).sum()) / (dims.n * width)
        )
    else:
        overall_mean = float(dims.mean[0]) if dims.n else float("nan")
        overall_var = float(dims.m2[0] / dims.n) if dims.n else float("nan")
    empty = dims.n == 0
    return KeyStats(
        key=key,
        shape=per_step,
        dtype=str(arr.dtype),
        count=int(dims.n * (width if per_dim else 1)),
        min=float("nan") if empty else float(dims.min.min()),
        max=float("nan") if empty else float(dims.max.max()),
        mean=overall_mean,
        std=float(np.sqrt(overall_var)),
        nonfinite=nonfinite,
        dim_min=dims.min if per_dim and not empty else None,
        dim_max=dims.max if per_dim and not empty else None,
        dim_mean=dims.mean if per_dim and not empty else None,
        dim_std=np.sqrt(dims.m2 / dims.n) if per_dim and not empty else None,
    )


def store_stats(
    store: EpisodeStore,
    keys: Sequence[str] | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, KeyStats]:
    """Statistics of every key (or the ones named)."""
    return {key: key_stats(store, key, progress) for key in (keys or store.keys)}
