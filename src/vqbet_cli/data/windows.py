"""Windows of consecutive steps within episodes, as pure index arithmetic.

A window of length L starting at step s of an episode covers s..s+L-1; starts may reach
`pad_before` steps before the episode and windows may end `pad_after` steps past it,
in which case the first or last step is repeated (the usual padding for observation
histories and action chunks).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np

from vqbet_cli.data.store import EpisodeStore


def window_starts(
    episode_ends: np.ndarray, length: int, pad_before: int = 0, pad_after: int = 0
) -> np.ndarray:
    """All windows as rows (episode, start) with `start` relative to the episode (may be < 0)."""
    if length < 1 or pad_before < 0 or pad_after < 0:
        raise ValueError("length must be >= 1 and paddings >= 0")
    ends = np.asarray(episode_ends, dtype=np.int64)
    lengths = np.diff(np.concatenate([[0], ends]))
    rows = []
    for episode, ep_len in enumerate(lengths):
        first, last = -pad_before, ep_len - length + pad_after
        if last >= first:
            starts = np.arange(first, last + 1, dtype=np.int64)
            rows.append(np.stack([np.full_like(starts, episode), starts], axis=1))
    return np.concatenate(rows) if rows else np.zeros((0, 2), dtype=np.int64)


def window_step_indices(episode_ends: np.ndarray, windows: np.ndarray, length: int) -> np.ndarray:
    """Global step indices (N, length) of windows, clipped to their episode (edge padding)."""
    ends = np.asarray(episode_ends, dtype=np.int64)
    starts_of_episode = np.concatenate([[0], ends[:-1]])
    episode, start = windows[:, 0], windows[:, 1]
    offsets = start[:, None] + np.arange(length)[None, :]
    ep_len = (ends - starts_of_episode)[episode]
    offsets = np.clip(offsets, 0, ep_len[:, None] - 1)
    return starts_of_episode[episode][:, None] + offsets


def iter_windows(
    store: EpisodeStore,
    keys: Sequence[str],
    length: int,
    *,
    pad_before: int = 0,
    pad_after: int = 0,
    batch_size: int = 256,
    shuffle: bool = False,
    seed: int = 0,
) -> Iterator[dict[str, np.ndarray]]:
    """Batches of windows {key: (B, length, ...)} read from an in-memory copy of the keys."""
    arrays: Mapping[str, np.ndarray] = {key: store.read(key) for key in keys}
    windows = window_starts(store.episode_ends, length, pad_before, pad_after)
    order = (
        np.random.default_rng(seed).permutation(len(windows))
        if shuffle
        else np.arange(len(windows))
    )
    for begin in range(0, len(order), batch_size):
        idx = window_step_indices(
            store.episode_ends, windows[order[begin : begin + batch_size]], length
        )
        yield {key: value[idx] for key, value in arrays.items()}
