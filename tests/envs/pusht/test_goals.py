"""PushT's commanded goals: a block pose that coverage is measured against."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vqbet_cli.envs.pusht.env import GOAL_POSE, PushTEnv, coverage
from vqbet_cli.envs.pusht.goals import GOALS

START = [100.0, 100.0, 300.0, 300.0, 0.5]  # agent x, y; block x, y, angle


def test_a_commanded_goal_pose_scores_coverage_against_it() -> None:
    env = PushTEnv()
    _, info = env.reset(options={"state": START})
    default = info["coverage"]
    assert default == pytest.approx(coverage(START[2:]))
    # The block where it stands, commanded as the goal: fully covered, a success at once.
    _, info = env.reset(options={"state": START, "goal_pose": START[2:]})
    assert info["coverage"] == pytest.approx(1.0) and info["is_success"]
    assert env.goal_pose == tuple(START[2:])
    # The next reset without a goal is back to the task's own goal.
    _, info = env.reset(options={"state": START})
    assert info["coverage"] == default and env.goal_pose is None


def test_the_task_goal_commanded_changes_nothing() -> None:
    env = PushTEnv()
    _, plain = env.reset(options={"state": START})
    _, same = env.reset(options={"state": START, "goal_pose": list(GOAL_POSE)})
    assert same["coverage"] == pytest.approx(plain["coverage"], abs=1e-12)


@pytest.mark.parametrize("bad", [[1.0, 2.0], [1.0, math.nan, 0.0], "up"])
def test_a_bad_goal_pose_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="goal_pose"):
        PushTEnv().reset(options={"goal_pose": bad})
    with pytest.raises(ValueError, match="goal_pose"):
        GOALS.reset_options({"goal_pose": bad})


def test_an_episodes_command_is_its_final_block_pose() -> None:
    states = np.array([[1, 2, 3, 4, 0.1], [5, 6, 7, 8, 0.2]], dtype=np.float32)
    command = GOALS.command({"state": states}, {})
    np.testing.assert_allclose(command["goal_pose"], [7, 8, 0.2], rtol=1e-6)
    assert GOALS.reset_options(command) == {"goal_pose": command["goal_pose"]}
