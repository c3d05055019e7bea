"""Goals by hindsight: which steps of an episode a training window is conditioned on.

A goal-conditioned policy reads g goal observations before its window (GoalConfig). In
training they come from the window's own episode: its last g steps (`final`), or a
segment ending at a step drawn uniformly after the window's last step (`future`). Both are
pure index arithmetic on (episode, step) rows, like data/windows.py; a goal never crosses
into another episode.
"""

from __future__ import annotations

import numpy as np
import torch

from vqbet_cli.config import GoalConfig
from vqbet_cli.data.store import episode_starts


def _episode_bounds(episode_ends: np.ndarray, windows: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per row: the episode's first global index, its length, and the row's step."""
    ends = np.asarray(episode_ends, dtype=np.int64)
    first = episode_starts(ends)
    episode, step = windows[:, 0], windows[:, 1]
    return first[episode], (ends - first)[episode], step


def final_goal_indices(episode_ends: np.ndarray, windows: np.ndarray, window: int) -> np.ndarray:
    """Global indices (N, g) of the last `window` steps of each row's episode, the first
    step repeated where the episode is shorter (the paper's o[N-g:N])."""
    first, length, _ = _episode_bounds(episode_ends, windows)
    offsets = length[:, None] - window + np.arange(window)[None, :]
    return first[:, None] + np.maximum(offsets, 0)


def future_goal_indices(
    episode_ends: np.ndarray, windows: np.ndarray, window: int, uniforms: np.ndarray
) -> np.ndarray:
    """Global indices (N, g) of a goal segment after each (episode, step) row.

    The segment ends at a step drawn from step+1 .. the episode's last step by the row's
    uniform in [0, 1), and starts `window` - 1 steps before, clipped so that it stays after
    the row's step (its first step repeated). The row at an episode's last step has no
    future: its goal is that step."""
    first, length, step = _episode_bounds(episode_ends, windows)
    last = length - 1
    lowest = np.minimum(step + 1, last)
    count = last - lowest + 1
    end = lowest + np.minimum((np.asarray(uniforms) * count).astype(np.int64), count - 1)
    offsets = end[:, None] - (window - 1) + np.arange(window)[None, :]
    return first[:, None] + np.maximum(offsets, lowest[:, None])


class GoalSampler:
    """The goal indices (B, g) of training rows, drawn per batch for `future` goals from a
    generator that is checkpointed with the run (resumed training draws the same)."""

    def __init__(
        self, episode_ends: np.ndarray, windows: np.ndarray, goal: GoalConfig, seed: int
    ) -> None:
        self.episode_ends, self.windows, self.goal = episode_ends, windows, goal
        self.generator = torch.Generator().manual_seed(seed)
        self._final = (
            torch.from_numpy(final_goal_indices(episode_ends, windows, goal.window))
            if goal.source == "final"
            else None
        )

    def __call__(self, rows: torch.Tensor) -> torch.Tensor:
        if self._final is not None:
            return self._final[rows.cpu()]
        uniforms = torch.rand(len(rows), generator=self.generator, dtype=torch.float64)
        picked = self.windows[rows.cpu().numpy()]
        return torch.from_numpy(
            future_goal_indices(self.episode_ends, picked, self.goal.window, uniforms.numpy())
        )
