"""UR3 BlockPush's commanded orders: the command a demo gives, the score, the sub-goals."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from vqbet_cli.envs.ur3blockpush.env import GOALS, UR3BlockPushEnv
from vqbet_cli.envs.ur3blockpush.goals import (
    blocks_reached,
    command,
    commanded_placed,
    reset_options,
)
from vqbet_cli.envs.ur3blockpush.metrics import ur3_metrics


def test_a_demo_commands_the_block_it_placed_first_and_a_failed_one_nothing() -> None:
    assert command({}, {"env_mode": 1, "success": True}) == {"first": 1}
    assert command({}, {"env_mode": 0, "success": False}) is None
    assert command({}, {"env_mode": -1, "success": True}) is None
    assert reset_options({"first": 0}) == {"first": 0}
    for bad in ({"first": 2}, {"first": True}, {}):
        with pytest.raises(ValueError, match='"first" is 0 or 1'):
            reset_options(bad)


def test_blocks_count_only_in_the_commanded_order() -> None:
    assert commanded_placed(0, [0, 1]) == 2
    assert commanded_placed(0, [0]) == 1
    assert commanded_placed(0, [1, 0]) == 0
    assert commanded_placed(1, [1, 0]) == 2 and commanded_placed(1, []) == 0


def test_the_environment_scores_a_commanded_order() -> None:
    env = UR3BlockPushEnv()
    state = [*GOALS[1], 0.0, 0.30, 0.08, 0.0, 0.15, 0.0]  # block 0 already on block 1's goal
    _, info = env.reset(options={"state": state, "first": 0})
    assert info["commanded_placed"] == 0 and not info["commanded_success"]
    _, info = env.reset(options={"state": [*GOALS[0], 0.0, *GOALS[1], 0.0, 0.15, 0.0], "first": 1})
    # Both placed at once: block 0 is recorded first, so the order is not the commanded one.
    assert info["placed"] == [0, 1] and info["commanded_placed"] == 0
    _, info = env.reset(seed=0)
    assert "commanded_placed" not in info  # no command, no commanded score


def test_goal_metrics_on_hand_made_episodes() -> None:
    def episode(placed, ordered):
        info = {"n_placed": len(placed), "mode": placed[0] if placed else -1}
        return SimpleNamespace(final_info={**info, "commanded_placed": ordered})

    metrics = ur3_metrics([episode([0, 1], 2), episode([1, 0], 0), episode([0], 1)])
    assert metrics["goal_blocks_mean"]["mean"] == pytest.approx(1.0)
    assert metrics["goal_success_rate"]["mean"] == pytest.approx(1 / 3)


def test_the_sub_goals_are_the_steps_where_each_block_first_reaches_its_goal() -> None:
    obs = np.zeros((6, 6))
    obs[:, 2:4] = (0.27, -0.08)
    obs[:, 4:6] = (0.27, 0.08)
    obs[2:, 2:4] = GOALS[0]  # block 0 in from step 2
    obs[4, 4:6] = GOALS[1]  # block 1 in at step 4, knocked out after
    np.testing.assert_array_equal(blocks_reached(obs), [0, 0, 1, 0, 1, 0])
    with pytest.raises(ValueError, match="sub-goals"):
        blocks_reached(np.zeros((3, 5)))
