"""BlockPush's commanded goals: which block into which target, scored by that assignment."""

from __future__ import annotations

import numpy as np
import pytest

from vqbet_cli.envs.blockpush.env import BlockPushEnv, sample_start_state
from vqbet_cli.envs.blockpush.goals import GOALS, commanded_placed, scene_goal
from vqbet_cli.envs.blockpush.metrics import blockpush_metrics
from vqbet_cli.evaluate.rollouts import Episode


def test_a_successful_demo_gives_its_assignment_and_a_failed_one_none() -> None:
    # Mode 2 * first block + its target: block 1 into target 0 first, so block 0 -> target 1.
    # "last": the block placed second.
    assert GOALS.command({}, {"env_mode": 2, "success": True}) == {"assignment": [1, 0], "last": 0}
    assert GOALS.command({}, {"env_mode": 1, "success": True}) == {"assignment": [1, 0], "last": 1}
    assert GOALS.command({}, {"env_mode": 3, "success": True}) == {"assignment": [0, 1], "last": 0}
    assert GOALS.command({}, {"env_mode": 0, "success": True}) == {"assignment": [0, 1], "last": 1}
    assert GOALS.command({}, {"env_mode": 0, "success": False}) is None
    assert GOALS.command({}, {"env_mode": -1, "success": True}) is None


@pytest.mark.parametrize("bad", [[0, 0], [1], [2, 0], "01", None])
def test_an_assignment_that_is_not_one_to_one_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match=r"\[0, 1\] or \[1, 0\]"):
        GOALS.reset_options({"assignment": bad})


def test_the_goal_of_a_scene_puts_each_block_on_its_commanded_target() -> None:
    first = sample_start_state(np.random.default_rng(0)).astype(np.float32)
    goal = scene_goal(first, {"assignment": [1, 0], "last": 0}, 3)
    assert goal.shape == (3, 16) and (goal == goal[0]).all()
    np.testing.assert_array_equal(goal[0, 0:2], first[9:11])  # block 0 on target 1
    np.testing.assert_array_equal(goal[0, 3:5], first[6:8])  # block 1 on target 0
    np.testing.assert_array_equal(goal[0, 6:12], first[6:12])  # the targets as they are
    # The pusher (and its target) just below block 0's target, where a last push ends.
    below = first[9:11] - np.array([0.0, 0.072], dtype=np.float32)
    np.testing.assert_allclose(goal[0, 12:14], below, atol=1e-6)
    np.testing.assert_allclose(goal[0, 14:16], below, atol=1e-6)
    # Without "last", block 1 is placed last: the pusher below its target (target 0).
    default = scene_goal(first, {"assignment": [1, 0]}, 1)
    np.testing.assert_allclose(default[0, 12:14], first[6:8] - [0.0, 0.072], atol=1e-6)
    with pytest.raises(ValueError, match='"last" is 0 or 1'):
        GOALS.reset_options({"assignment": [1, 0], "last": 2})


def _on_targets(swap: bool) -> np.ndarray:
    """A start state whose blocks already sit in the targets (swapped: b0 in t1)."""
    state = sample_start_state(np.random.default_rng(1))
    t0, t1 = state[6:8].copy(), state[9:11].copy()
    state[0:2], state[3:5] = (t1, t0) if swap else (t0, t1)
    return state


def test_the_env_scores_the_commanded_assignment() -> None:
    env = BlockPushEnv()
    _, info = env.reset(options={"state": _on_targets(False), "assignment": [0, 1]})
    assert info["is_success"] and info["commanded_success"] and info["commanded_placed"] == 2
    _, info = env.reset(options={"state": _on_targets(False), "assignment": [1, 0]})
    assert info["is_success"] and not info["commanded_success"]
    assert info["commanded_placed"] == 0
    _, info = env.reset(options={"state": _on_targets(True)})
    assert "commanded_success" not in info
    assert commanded_placed([1, 0], [[0, 1]]) == 1


def test_metrics_add_the_commanded_success_rate() -> None:
    episodes = []
    for hit in (True, False, True, True):
        episode = Episode(seed=0)
        episode.record_info({"n_placed": 2, "mode": 0, "commanded_success": hit})
        episodes.append(episode)
    assert blockpush_metrics(episodes)["goal_success_rate"]["mean"] == pytest.approx(0.75)
    assert "goal_success_rate" not in blockpush_metrics(episodes[:0] + [Episode(seed=1)])
