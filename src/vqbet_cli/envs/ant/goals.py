"""Multimodal Ant's commanded goals: which corners to walk to, in which order.

The corners never move, so a demonstration's final observation (the Ant at its fourth
corner) says little about the order; a commanded order is given as the `sequence` of the
demonstration's sub-goals (docs/goals.md): the Ant's state as it reached each corner. The
command is the demonstration's first COMMANDED corners in its order (`meta/env_mode`, which
`vqbet data collect` records; two, as the paper's conditional Ant), and the score is how
many corners were reached in the commanded order from the start (`commanded_reached`: the
longest start of the command that the episode's reached corners begin with)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.envs.spec import GoalTask, first_steps

MODE_META = "env_mode"
COMMANDED = 2


def command(arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, Any] | None:
    """{"goals": the first COMMANDED corners of a demonstration that reached all four}
    (None otherwise)."""
    from vqbet_cli.envs.ant.env import ORDERS

    mode = int(meta[MODE_META])
    if not 0 <= mode < len(ORDERS):
        return None
    return {"goals": list(ORDERS[mode][:COMMANDED])}


def commanded_goals(goal: Mapping[str, Any]) -> list[int]:
    """The commanded corners; a ValueError unless 1 to 4 distinct goal numbers 0..3."""
    from vqbet_cli.envs.ant.env import N_GOALS

    goals = goal.get("goals")
    if (
        not isinstance(goals, list | tuple)
        or not 1 <= len(goals) <= N_GOALS
        or any(isinstance(g, bool) or g not in range(N_GOALS) for g in goals)
        or len(set(goals)) != len(goals)
    ):
        raise ValueError(
            f'an Ant goal\'s "goals" is 1 to {N_GOALS} distinct corners 0..{N_GOALS - 1}, in'
            " the order to reach them"
        )
    return [int(g) for g in goals]


def reset_options(goal: Mapping[str, Any]) -> dict[str, Any]:
    return {"goals": commanded_goals(goal)}


def commanded_reached(commanded: Sequence[int], reached: Sequence[int]) -> int:
    """Corners reached in the commanded order: the longest start of `commanded` that
    `reached` begins with (a detour to another corner first ends the count)."""
    done = 0
    for goal, wanted in zip(reached, commanded, strict=False):
        if goal != wanted:
            break
        done += 1
    return done


def corners_reached(obs: Any) -> np.ndarray:
    """A bool per step of an episode's observations (T, 37): true where the torso is first
    within GOAL_RADIUS of a corner (corners stay reached, so once per corner at most)."""
    from vqbet_cli.envs.ant.env import GOAL_RADIUS, GOALS, OBS_DIM

    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[1] != OBS_DIM:
        raise ValueError(f"Ant sub-goals are read off ({OBS_DIM},) observations")
    inside = (np.hypot(*(obs[:, :2] - np.asarray(goal)).T) <= GOAL_RADIUS for goal in GOALS)
    return first_steps(inside, len(obs))


GOALS = GoalTask(
    keys=(),
    meta_keys=(MODE_META,),
    command=command,
    reset_options=reset_options,
    keys_help="goals: 1 to 4 distinct corners 0..3 (0 (0, 0), 1 (16, 0), 2 (0, 16), 3 (16, 16)),"
    " in the order to reach them",
    main_metric="goal_goals_mean",
    subgoals=corners_reached,
)
