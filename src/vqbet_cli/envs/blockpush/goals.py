"""BlockPush's commanded goals: which block goes into which target.

The targets move with every scene, so a goal is not a demonstration's final observation
but this episode's own scene made to look like one (`scene_goal`): each block at its
commanded target's centre, and the pusher where the demonstrations leave it, just behind
the block placed last (pushed from below, as from the pusher's start). The command comes
from a successful demonstration's assignment and order (its recorded first placement,
`meta/env_mode`, fixes both), and the episode succeeds for the command when both blocks end
in their commanded targets (`commanded_success`); the order only shapes the goal."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.envs.spec import GoalTask

# The assignments: the target of block 0 and of block 1.
ASSIGNMENTS = ([0, 1], [1, 0])
BLOCK_XY = ((0, 1), (3, 4))  # observation indices of each block's x, y
TARGET_XY = ((6, 7), (9, 10))
PUSHER_XY, PUSHER_TARGET_XY = (12, 13), (14, 15)


def command(arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, Any] | None:
    """{"assignment": [target of block 0, target of block 1], "last": the block placed
    second} of a demonstration that placed both blocks (None otherwise)."""
    from vqbet_cli.envs.blockpush.env import N_MODES

    mode = int(meta["env_mode"])
    if not bool(meta["success"]) or not 0 <= mode < N_MODES:
        return None
    block, target = divmod(mode, 2)
    targets = [target, 1 - target] if block == 0 else [1 - target, target]
    return {"assignment": targets, "last": 1 - block}


def assignment(goal: Mapping[str, Any]) -> list[int]:
    """The commanded targets of blocks 0 and 1; a ValueError unless one of ASSIGNMENTS."""
    value = goal.get("assignment")
    if not isinstance(value, list | tuple) or [v for v in value] not in ASSIGNMENTS:
        raise ValueError("a BlockPush goal's assignment is [0, 1] or [1, 0] (each block's target)")
    return [int(v) for v in value]


def reset_options(goal: Mapping[str, Any]) -> dict[str, Any]:
    last_block(goal)  # checked with the rest of the goal, though the env scores no order
    return {"assignment": assignment(goal)}


def last_block(goal: Mapping[str, Any]) -> int:
    """The block the goal has placed last (its "last", 1 where it says none); a ValueError
    unless 0 or 1."""
    value = goal.get("last", 1)
    if isinstance(value, bool) or value not in (0, 1):
        raise ValueError('a BlockPush goal\'s "last" is 0 or 1 (the block placed second)')
    return int(value)


def scene_goal(first: np.ndarray, goal: Mapping[str, Any], window: int) -> np.ndarray:
    """The goal observations (window, 16) of a scene: its first observation with each block
    moved onto its commanded target, and the pusher (and its target) just behind the block
    placed last: below its target by the block's half size, the pusher's radius and the
    distance at which a block counts as in (where a demonstration's last push ends)."""
    from vqbet_cli.envs.blockpush.env import BLOCK_SIZE, GOAL_DISTANCE, PUSHER_RADIUS

    targets = assignment(goal)
    obs = np.asarray(first, dtype=np.float32).copy()
    for block, target in enumerate(targets):
        obs[list(BLOCK_XY[block])] = obs[list(TARGET_XY[target])]
    behind = obs[list(TARGET_XY[targets[last_block(goal)]])].copy()
    behind[1] -= BLOCK_SIZE / 2 + PUSHER_RADIUS + GOAL_DISTANCE
    obs[list(PUSHER_XY)] = behind
    obs[list(PUSHER_TARGET_XY)] = behind
    return np.repeat(obs[None], window, axis=0)


def commanded_placed(targets: Sequence[int], placements: Sequence[Sequence[int]]) -> int:
    """How many blocks were placed into their commanded target."""
    return sum(int(t) == targets[int(b)] for b, t in placements)


GOALS = GoalTask(
    keys=(),
    meta_keys=("env_mode", "success"),
    command=command,
    reset_options=reset_options,
    keys_help=(
        "assignment: [target of block 0, target of block 1], [0, 1] or [1, 0]; "
        "last: the block placed second, 0 or 1 (default 1)"
    ),
    main_metric="goal_success_rate",
    scene_goal=scene_goal,
)
