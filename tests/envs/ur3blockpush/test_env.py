"""UR3 BlockPush: seeded resets, the arm following its target, the goal rule on hand-made
states, the expert, and refused actions."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from vqbet_cli.envs.registry import get_spec, make_env
from vqbet_cli.envs.ur3blockpush.env import (
    BLOCK_JITTER,
    BLOCK_START,
    GOAL_RADIUS,
    GOALS,
    MAX_ACTION,
    OBS_DIM,
    TIP_Z,
    UR3BlockPushEnv,
    mode_name,
)
from vqbet_cli.envs.ur3blockpush.expert import UR3BlockPushOracle, make_expert
from vqbet_cli.envs.ur3blockpush.metrics import ur3_metrics, ur3_outcome


def _state(block0, block1, effector=(0.15, 0.0)) -> list[float]:
    return [*block0, 0.0, *block1, 0.0, *effector]


def test_reset_by_seed_is_reproducible_and_in_the_start_boxes() -> None:
    env = UR3BlockPushEnv()
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and a.shape == (OBS_DIM,) and a.dtype == np.float32
    for k, (cx, cy) in enumerate(BLOCK_START):
        x, y = a[2 + 2 * k : 4 + 2 * k]
        assert abs(x - cx) <= BLOCK_JITTER + 1e-6 and abs(y - cy) <= BLOCK_JITTER + 1e-6
    np.testing.assert_allclose(a[:2], (0.15, 0.0), atol=1e-4)  # the IK put the tip there


def test_the_tip_follows_its_target_at_the_fixed_height() -> None:
    env = UR3BlockPushEnv()
    env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step([MAX_ACTION, -MAX_ACTION / 2])
    for _ in range(3):  # let it settle on the last target
        obs, *_ = env.step([0.0, 0.0])
    np.testing.assert_allclose(obs[:2], env.target[:2], atol=2e-3)
    np.testing.assert_allclose(env.target[:2], (0.15 + 10 * MAX_ACTION, -5 * MAX_ACTION))
    assert abs(env.arm.data.site_xpos[env.arm.tip][2] - TIP_Z) < 3e-3


def test_actions_are_clipped_and_the_target_stays_in_the_workspace() -> None:
    env = UR3BlockPushEnv()
    env.reset(seed=0)
    env.step([5.0, 0.0])
    assert env.target[0] == pytest.approx(0.15 + MAX_ACTION)
    for _ in range(40):
        env.step([-MAX_ACTION, 0.0])
    assert env.target[0] == pytest.approx(0.1)


@pytest.mark.parametrize("action", [[np.nan, 0.0], [0.0], [0.0, 0.0, 0.0], [[0.0, 0.0]]])
def test_bad_actions_are_refused_with_a_clear_error(action) -> None:
    env = UR3BlockPushEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="2 finite numbers"):
        env.step(action)


def test_a_block_counts_within_the_goal_radius_of_its_own_goal_and_stays_placed() -> None:
    env = UR3BlockPushEnv()
    inside = (GOALS[1][0] - GOAL_RADIUS + 0.005, GOALS[1][1])
    outside = (GOALS[0][0] - GOAL_RADIUS - 0.01, GOALS[0][1])
    _, info = env.reset(options={"state": _state(outside, inside)})
    assert info["placed"] == [1] and info["mode"] == 1 and info["n_placed"] == 1
    assert not info["is_success"]
    # Block 0 on block 1's goal does not count: each block has its own.
    _, info = env.reset(options={"state": _state((GOALS[1][0], GOALS[1][1] - 0.06), outside)})
    assert info["n_placed"] == 0
    _, info = env.reset(options={"state": _state(GOALS[0], GOALS[1])})
    assert info["is_success"] and info["n_placed"] == 2


def test_the_state_round_trips() -> None:
    env = UR3BlockPushEnv()
    env.reset(seed=5)
    for _ in range(5):
        env.step([0.01, 0.005])
    state = env.get_state()
    other = UR3BlockPushEnv()
    obs, _ = other.reset(options={"state": state})
    np.testing.assert_allclose(other.get_state(), state, atol=1e-6)
    np.testing.assert_allclose(obs[2:], env._observation()[2:], atol=1e-6)
    with pytest.raises(ValueError, match="8 finite numbers"):
        other.reset(options={"state": [0.0] * 7})


@pytest.mark.parametrize("mode", [0, 1])
def test_the_expert_completes_a_fixed_seed_in_its_order(mode: int) -> None:
    env = UR3BlockPushEnv()
    expert = UR3BlockPushOracle(mode, np.random.default_rng(0))
    obs, _ = env.reset(seed=11)
    expert.reset(obs)
    for _ in range(400):
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert terminated and info["is_success"] and info["mode"] == mode and reward == 1.0


def test_make_expert_draws_both_orders_and_is_seeded() -> None:
    env = UR3BlockPushEnv()
    modes = [make_expert(env, np.random.default_rng(s)).mode for s in range(40)]
    assert set(modes) == {0, 1}
    a, b = make_expert(env, np.random.default_rng(7)), make_expert(env, np.random.default_rng(7))
    assert (a.mode, a.speed) == (b.mode, b.speed)


def test_an_episode_is_cut_at_max_steps() -> None:
    env = UR3BlockPushEnv(max_steps=3)
    env.reset(seed=0)
    results = [env.step([0.0, 0.0]) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]


def test_metrics_and_outcomes_on_hand_made_episodes() -> None:
    def episode(placed: list[int]) -> SimpleNamespace:
        info = {"n_placed": len(placed), "mode": placed[0] if placed else -1}
        return SimpleNamespace(final_info=info)

    episodes = [episode([0, 1]), episode([1, 0]), episode([1]), episode([])]
    metrics = ur3_metrics(episodes)
    assert metrics["blocks_mean"]["mean"] == pytest.approx(5 / 4)
    assert metrics["p1"]["mean"] == pytest.approx(3 / 4)
    assert metrics["p2"]["mean"] == pytest.approx(2 / 4)
    assert metrics["mode_counts"] == [1, 1]
    assert metrics["mode_entropy_bits"] == pytest.approx(1.0)
    assert ur3_outcome({"n_placed": 2, "mode": 1}) == mode_name(1) == "block 1 first"
    assert ur3_outcome({"n_placed": 1, "mode": 1}) is None


def test_the_registry_makes_it_and_its_expert_collects() -> None:
    spec = get_spec("ur3blockpush")
    env = make_env("ur3blockpush")
    assert isinstance(env, UR3BlockPushEnv) and spec.fps == 20
    assert math.isclose(spec.memory_mb or 0.0, 1.1)
    from vqbet_cli.collect.episodes import run_expert_episode

    episode = run_expert_episode("ur3blockpush", seed=2, noise=0.0)
    assert episode.success and episode.obs.shape[1] == OBS_DIM
    assert episode.mode == episode.env_mode


@pytest.mark.slow
def test_render_gives_an_image() -> None:
    env = UR3BlockPushEnv(render_mode="rgb_array", render_size=32)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame is not None and frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    assert frame.std() > 0
