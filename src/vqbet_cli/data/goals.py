"""Goals by hindsight: which steps of an episode a training window is conditioned on.

A goal-conditioned policy reads g goal observations before its window (GoalConfig). In
training they come from the window's own episode: its last g steps (`final`), a segment
ending at a step drawn uniformly after the window's last step (`future`), or the segment
ending where the episode next reaches one of its environment's named sub-goals after the
window (`subgoal`: Kitchen's tasks). All are index arithmetic on (episode, step) rows, like
data/windows.py; a goal never crosses into another episode.
"""

from __future__ import annotations

from collections.abc import Callable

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


def subgoal_goal_indices(
    episode_ends: np.ndarray, windows: np.ndarray, window: int, reached: np.ndarray
) -> np.ndarray:
    """Global indices (N, g) of the segment ending at the first step after each row's step
    where a sub-goal is reached (`reached`, a bool per global step), or at the episode's
    last step where none is left; clipped like `future` so that it stays after the row's
    step."""
    first, length, step = _episode_bounds(episode_ends, windows)
    last = first + length - 1
    lowest = first + np.minimum(step + 1, length - 1)
    # The next marked step from `lowest` on (a sentinel past every step where none is);
    # one in a later episode lies past this episode's last step, which then ends the goal.
    marked = np.append(np.flatnonzero(np.asarray(reached, dtype=bool)), np.iinfo(np.int64).max)
    end = np.minimum(marked[np.searchsorted(marked, lowest)], last)
    offsets = end[:, None] - (window - 1) + np.arange(window)[None, :]
    return np.maximum(offsets, lowest[:, None])


def subgoal_marker(env: str | None) -> Callable[[np.ndarray], np.ndarray]:
    """The data's environment's sub-goal marker (GoalTask.subgoals); a UsageError where it
    names none."""
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import UsageError

    spec = get_spec(env) if env else None
    marker = spec.goals.subgoals if spec is not None and spec.goals is not None else None
    if marker is None:
        raise UsageError(
            "goal source 'subgoal' needs data of an environment with named sub-goals "
            f"(kitchen's tasks); this data's environment is {env or 'not recorded'}"
        )
    return marker


def subgoals_reached(env: str | None, obs: np.ndarray, episode_ends: np.ndarray) -> np.ndarray:
    """Per global step: whether its episode reaches one of the environment's named
    sub-goals there, marked episode by episode."""
    marker = subgoal_marker(env)
    ends = np.asarray(episode_ends, dtype=np.int64)
    reached = np.zeros(len(obs), dtype=bool)
    for start, end in zip(episode_starts(ends), ends, strict=True):
        reached[start:end] = marker(np.asarray(obs[start:end]))
    return reached


class GoalSampler:
    """The goal indices (B, g) of training rows, drawn per batch for `future` goals from a
    generator that is checkpointed with the run (resumed training draws the same). `final`
    and `subgoal` goals are fixed per row; `subgoal` needs `reached` (subgoals_reached)."""

    def __init__(
        self,
        episode_ends: np.ndarray,
        windows: np.ndarray,
        goal: GoalConfig,
        seed: int,
        reached: np.ndarray | None = None,
    ) -> None:
        self.episode_ends, self.windows, self.goal = episode_ends, windows, goal
        self.generator = torch.Generator().manual_seed(seed)
        fixed = None
        if goal.source == "final":
            fixed = final_goal_indices(episode_ends, windows, goal.window)
        elif goal.source == "subgoal":
            if reached is None:
                raise ValueError("subgoal goals need the steps where sub-goals are reached")
            fixed = subgoal_goal_indices(episode_ends, windows, goal.window, reached)
        self._fixed = None if fixed is None else torch.from_numpy(fixed)

    def __call__(self, rows: torch.Tensor) -> torch.Tensor:
        if self._fixed is not None:
            return self._fixed[rows.cpu()]
        uniforms = torch.rand(len(rows), generator=self.generator, dtype=torch.float64)
        picked = self.windows[rows.cpu().numpy()]
        return torch.from_numpy(
            future_goal_indices(self.episode_ends, picked, self.goal.window, uniforms.numpy())
        )
