"""Goals by hindsight: which steps of an episode a training window is conditioned on.

A goal-conditioned policy reads g goal observations before its window (GoalConfig). In
training they come from the window's own episode: its last g steps (`final`), a segment
ending at a step drawn uniformly after the window's last step (`future`), or the segment
ending where the episode next reaches one of its environment's named sub-goals after the
window (`subgoal`: Kitchen's tasks), or the steps where the episode first reached each of
its sub-goals, in that order (`sequence`: a goal that says which tasks and in which order;
a final state says which only). All are index arithmetic on (episode, step) rows, like
data/windows.py; a goal never crosses into another episode. Where the environment builds
its commanded goals from the scene (`GoalTask.scene_goal`: BlockPush), `scene` gives each
episode the goal evaluation would build for it: its first observation and the command it
fulfilled; an episode that fulfilled none keeps its final steps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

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


def episode_final_indices(episode_ends: np.ndarray, window: int) -> np.ndarray:
    """Global indices (E, g) of each episode's last `window` steps, its first step repeated
    where the episode is shorter (the paper's o[N-g:N])."""
    ends = np.asarray(episode_ends, dtype=np.int64)
    first = episode_starts(ends)
    offsets = (ends - first)[:, None] - window + np.arange(window)[None, :]
    return first[:, None] + np.maximum(offsets, 0)


def final_goal_indices(episode_ends: np.ndarray, windows: np.ndarray, window: int) -> np.ndarray:
    """Global indices (N, g) of the last `window` steps of each row's episode
    (episode_final_indices)."""
    return episode_final_indices(episode_ends, window)[np.asarray(windows)[:, 0]]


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


def episode_sequence_indices(
    episode_ends: np.ndarray, window: int, reached: np.ndarray
) -> np.ndarray:
    """Global indices (E, g) of each episode's sequence goal: the m steps where `reached`
    marks a sub-goal, in order, spread over the g slots (slot j holds the (j * m // g)-th,
    so with m <= g each appears, the first ones first); the episode's last g steps (as
    `final`) where it marks none."""
    ends = np.asarray(episode_ends, dtype=np.int64)
    marked = np.asarray(reached, dtype=bool)
    slots = np.arange(window)
    goals = episode_final_indices(ends, window)  # kept where an episode marks none
    for episode, (start, end) in enumerate(zip(episode_starts(ends), ends, strict=True)):
        steps = start + np.flatnonzero(marked[start:end])
        if len(steps):
            goals[episode] = steps[slots * len(steps) // window]
    return goals


def sequence_goal_indices(
    episode_ends: np.ndarray, windows: np.ndarray, window: int, reached: np.ndarray
) -> np.ndarray:
    """Global indices (N, g) of each row's episode's sequence goal (episode_sequence_indices)."""
    return episode_sequence_indices(episode_ends, window, reached)[np.asarray(windows)[:, 0]]


def commanded_observations(
    obs: np.ndarray, window: int, source: str = "final", env: str | None = None
) -> np.ndarray:
    """The goal (window, O) one episode's observations (T, O) give, built as a policy
    trained on `source` goals takes them: its sub-goal steps in order for `sequence`
    (`env` names the marker), its last steps otherwise (the first repeated where the
    episode is shorter)."""
    obs = np.asarray(obs, dtype=np.float32)
    ends = np.array([len(obs)])
    if source == "sequence":
        index = episode_sequence_indices(ends, window, subgoals_reached(env, obs, ends))
    else:
        index = episode_final_indices(ends, window)
    return obs[index[0]]


def subgoal_marker(env: str | None, source: str = "subgoal") -> Callable[[np.ndarray], np.ndarray]:
    """The data's environment's sub-goal marker (GoalTask.subgoals); a UsageError where it
    names none (`source`: the goal source that needs it, for the message)."""
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import UsageError

    spec = get_spec(env) if env else None
    marker = spec.goals.subgoals if spec is not None and spec.goals is not None else None
    if marker is None:
        raise UsageError(
            f"goal source '{source}' needs data of an environment with named sub-goals "
            f"(kitchen's tasks); this data's environment is {env or 'not recorded'}"
        )
    return marker


def check_goal_source(source: str, env: str | None) -> None:
    """Refuse, in one line, a goal source that the data's environment cannot give."""
    if source in ("subgoal", "sequence"):
        subgoal_marker(env, source)
    elif source == "scene":
        scene_task(env)


def subgoals_reached(env: str | None, obs: np.ndarray, episode_ends: np.ndarray) -> np.ndarray:
    """Per global step: whether its episode reaches one of the environment's named
    sub-goals there, marked episode by episode."""
    marker = subgoal_marker(env)
    ends = np.asarray(episode_ends, dtype=np.int64)
    reached = np.zeros(len(obs), dtype=bool)
    for start, end in zip(episode_starts(ends), ends, strict=True):
        reached[start:end] = marker(np.asarray(obs[start:end]))
    return reached


def episode_commands(
    path: Path | str, env: str, task: Any, episodes: Sequence[int] | None = None
) -> dict[int, dict[str, Any]]:
    """{episode: the command it fulfilled} for the episodes of the store at `path` (of
    `episodes`, default all) that fulfilled one of `env`'s GoalTask `task` (a Kitchen demo
    that did four tasks, a BlockPush demo that placed both blocks)."""
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.errors import DataError

    store = EpisodeStore.open(path)
    missing = [key for key in task.keys if key not in store.keys]
    if missing:
        raise DataError(f"{path}: no key {', '.join(missing)} to draw {env} goals from")
    absent = [name for name in task.meta_keys if name not in store.meta_keys]
    if absent:
        raise DataError(f"{path}: no episode metadata {', '.join(absent)} to draw {env} goals from")
    meta = {name: store.meta(name) for name in task.meta_keys}
    # Each key read once, whole, and sliced per episode (not one read per episode).
    columns = {key: store.read(key) for key in task.keys}
    pool = range(store.n_episodes) if episodes is None else [int(e) for e in episodes]
    commands = {}
    for episode in pool:
        steps = store.episode_slice(episode)
        arrays = {key: value[steps] for key, value in columns.items()}
        fulfilled = task.command(arrays, {name: meta[name][episode] for name in meta})
        if fulfilled is not None:
            commands[episode] = fulfilled
    return commands


def scene_task(env: str | None) -> Any:
    """The data's environment's GoalTask where it builds goals from the scene; a UsageError
    where it does not."""
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import UsageError

    spec = get_spec(env) if env else None
    task = spec.goals if spec is not None else None
    if task is None or task.scene_goal is None:
        raise UsageError(
            "goal source 'scene' needs data of an environment that builds its goals from the"
            f" scene (blockpush); this data's environment is {env or 'not recorded'}"
        )
    return task


def scene_goal_observations(
    path: Path | str, env: str | None, obs: np.ndarray, episode_ends: np.ndarray, window: int
) -> np.ndarray:
    """(E, window, O): each episode's goal as evaluation builds a commanded one (its first
    observation with the command it fulfilled, `GoalTask.scene_goal`), or its last
    `window` steps where it fulfilled none (a failed demo)."""
    task = scene_task(env)
    ends = np.asarray(episode_ends, dtype=np.int64)
    first = episode_starts(ends)
    goals = np.asarray(obs, dtype=np.float32)[episode_final_indices(ends, window)]
    for episode, command in episode_commands(path, str(env), task).items():
        goals[episode] = task.scene_goal(obs[first[episode]], command, window)
    return goals


class GoalSampler:
    """The goal indices (B, g) of training rows, drawn per batch for `future` goals from a
    generator that is checkpointed with the run (resumed training draws the same). `final`,
    `subgoal`, `sequence` and `scene` goals are fixed per row; `subgoal` and `sequence`
    need `reached` (subgoals_reached), `scene` the episodes' goals
    (scene_goal_observations), which are not steps of the data: their rows are
    `extra_obs`, indexed after the data's steps."""

    def __init__(
        self,
        episode_ends: np.ndarray,
        windows: np.ndarray,
        goal: GoalConfig,
        seed: int,
        reached: np.ndarray | None = None,
        scene: np.ndarray | None = None,
    ) -> None:
        self.episode_ends, self.windows, self.goal = episode_ends, windows, goal
        self.generator = torch.Generator().manual_seed(seed)
        self.extra_obs: np.ndarray | None = None
        fixed = None
        if goal.source == "scene":
            if scene is None:
                raise ValueError("scene goals need each episode's goal observations")
            n_steps = int(np.asarray(episode_ends)[-1])
            episode = np.asarray(windows)[:, 0, None]
            fixed = n_steps + episode * goal.window + np.arange(goal.window)[None, :]
            self.extra_obs = np.ascontiguousarray(scene, dtype=np.float32).reshape(
                -1, scene.shape[-1]
            )
        elif goal.source == "final":
            fixed = final_goal_indices(episode_ends, windows, goal.window)
        elif goal.source in ("subgoal", "sequence"):
            if reached is None:
                raise ValueError(f"{goal.source} goals need the steps where sub-goals are reached")
            indices = subgoal_goal_indices if goal.source == "subgoal" else sequence_goal_indices
            fixed = indices(episode_ends, windows, goal.window, reached)
        self._fixed = None if fixed is None else torch.from_numpy(fixed)

    def __call__(self, rows: torch.Tensor) -> torch.Tensor:
        if self._fixed is not None:
            return self._fixed[rows.cpu()]
        uniforms = torch.rand(len(rows), generator=self.generator, dtype=torch.float64)
        picked = self.windows[rows.cpu().numpy()]
        return torch.from_numpy(
            future_goal_indices(self.episode_ends, picked, self.goal.window, uniforms.numpy())
        )
