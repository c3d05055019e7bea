"""PushT's commanded goals: a block pose, taken from where a demonstration left the block.

Coverage and success are then measured against that pose (`PushTEnv.reset(options=
{"goal_pose": ...})`) instead of the task's fixed goal."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from vqbet_cli.envs.spec import GoalTask

# The store's state rows: agent x, y, then the block's x, y and angle.
STATE_KEY = "state"


def command(arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, Any]:
    """The block's final pose in an episode, as the command {"goal_pose": [x, y, angle]}."""
    final = np.asarray(arrays[STATE_KEY], dtype=np.float64)[-1]
    return {"goal_pose": [float(v) for v in final[2:5]]}


def reset_options(goal: Mapping[str, Any]) -> dict[str, Any]:
    """{"goal_pose": [x, y, angle]}; a ValueError unless that is 3 finite numbers."""
    from vqbet_cli.envs.options import vector_option

    pose = vector_option(dict(goal), "goal_pose", 3)
    if pose is None:
        raise ValueError("a PushT goal needs goal_pose")
    return {"goal_pose": [float(v) for v in pose]}


GOALS = GoalTask(
    keys=(STATE_KEY,),
    command=command,
    reset_options=reset_options,
    keys_help="goal_pose: the block's (x, y, angle) in world pixels and radians",
)
