"""UR3 BlockPush's commanded goals: which block goes first.

The goal circles never move, so a demonstration's final observation (both blocks in their
circles) says nothing about the order; a commanded order is given as the `sequence` of the
demonstration's sub-goals (docs/goals.md): the scene just after its first block was placed,
then after its second. The command is the demonstration's first block (`meta/env_mode`,
which `vqbet data collect` records), and the score is how many blocks were placed in the
commanded order (`commanded_placed`: 2 when the commanded block went first and the other
followed, 1 when only the commanded one was placed, else 0)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.envs.spec import GoalTask, first_steps

MODE_META = "env_mode"


def command(arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, Any] | None:
    """{"first": the block a demonstration placed first}, of one that placed both (None
    otherwise)."""
    mode = int(meta[MODE_META])
    if not bool(meta.get("success", True)) or mode not in (0, 1):
        return None
    return {"first": mode}


def first_block(goal: Mapping[str, Any]) -> int:
    """The commanded first block; a ValueError unless 0 or 1."""
    value = goal.get("first")
    if isinstance(value, bool) or value not in (0, 1):
        raise ValueError('a UR3 BlockPush goal\'s "first" is 0 or 1 (the block to place first)')
    return int(value)


def reset_options(goal: Mapping[str, Any]) -> dict[str, Any]:
    return {"first": first_block(goal)}


def commanded_placed(first: int, placed: Sequence[int]) -> int:
    """Blocks placed in the commanded order: the longest start of (first, other) that the
    placements begin with."""
    done = 0
    for block, wanted in zip(placed, (first, 1 - first), strict=False):
        if block != wanted:
            break
        done += 1
    return done


def blocks_reached(obs: Any) -> np.ndarray:
    """A bool per step of an episode's observations (T, 6): true where a block is first
    within its goal circle (placements are sticky, so once per block at most)."""
    from vqbet_cli.envs.ur3blockpush.env import GOAL_RADIUS, GOALS, OBS_DIM

    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[1] != OBS_DIM:
        raise ValueError(f"UR3 BlockPush sub-goals are read off ({OBS_DIM},) observations")
    inside = (
        np.hypot(*(obs[:, 2 + 2 * k : 4 + 2 * k] - np.asarray(goal)).T) <= GOAL_RADIUS
        for k, goal in enumerate(GOALS)
    )
    return first_steps(inside, len(obs))


GOALS = GoalTask(
    keys=(),
    meta_keys=(MODE_META, "success"),
    command=command,
    reset_options=reset_options,
    keys_help="first: 0 or 1, the block to place first",
    main_metric="goal_blocks_mean",
    subgoals=blocks_reached,
)
