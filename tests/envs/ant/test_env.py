"""Multimodal Ant: seeded resets, the goal rule on hand-made states, the state round trip,
the expert, the metrics, and refused actions."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from vqbet_cli.envs.ant.env import (
    GOAL_RADIUS,
    GOALS,
    N_GOALS,
    NQ,
    NV,
    OBS_DIM,
    ORDERS,
    START_BOX,
    AntArenaEnv,
    mode_name,
    order_mode,
)
from vqbet_cli.envs.ant.expert import AntExpert, make_expert
from vqbet_cli.envs.ant.metrics import ant_metrics, ant_outcome
from vqbet_cli.envs.registry import get_spec, make_env


def _state(env: AntArenaEnv, xy: tuple[float, float], reached: list[int]) -> np.ndarray:
    """The standing pose at `xy`, at rest, with `reached` already reached in that order."""
    qpos = env.init_qpos.copy()
    qpos[:2] = xy
    slots = [*reached, *[-1] * (N_GOALS - len(reached))]
    return np.concatenate([qpos, np.zeros(NV), slots])


def test_reset_by_seed_is_reproducible_and_in_the_start_box() -> None:
    env = AntArenaEnv()
    a, info = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and a.shape == (OBS_DIM,) and a.dtype == np.float32
    assert all(START_BOX[0] <= v <= START_BOX[1] for v in a[:2])
    np.testing.assert_allclose(a[-2 * N_GOALS :], np.ravel(GOALS))
    assert info["n_reached"] == 0 and info["upright"]


@pytest.mark.parametrize("action", [[np.nan] * 8, [0.0] * 7, [0.0] * 9, [[0.0] * 8]])
def test_bad_actions_are_refused_with_a_clear_error(action) -> None:
    env = AntArenaEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="8 finite motor commands"):
        env.step(action)


def test_a_goal_counts_within_its_radius_and_stays_reached() -> None:
    env = AntArenaEnv()
    inside = (GOALS[2][0] + GOAL_RADIUS - 0.05, GOALS[2][1])
    _, info = env.reset(options={"state": _state(env, inside, [])})
    assert info["reached"] == [2] and info["mode"] == -1 and not info["is_success"]
    outside = (GOALS[2][0] + GOAL_RADIUS + 0.05, GOALS[2][1])
    _, info = env.reset(options={"state": _state(env, outside, [])})
    assert info["reached"] == []
    # Three reached already, the Ant on the fourth: the episode succeeds in that order.
    _, info = env.reset(options={"state": _state(env, GOALS[3], [1, 0, 2])})
    assert info["reached"] == [1, 0, 2, 3] and info["is_success"]
    assert info["mode"] == order_mode([1, 0, 2, 3]) and mode_name(info["mode"]) == "1 > 0 > 2 > 3"
    # Walking away keeps them reached.
    _, info = env.reset(options={"state": _state(env, (8.0, 8.0), [3])})
    _, reward, terminated, _, info = env.step(np.zeros(8))
    assert info["reached"] == [3] and reward == 0.0 and not terminated


def test_the_fourth_goal_ends_the_episode_with_a_reward_per_goal() -> None:
    env = AntArenaEnv()
    env.reset(options={"state": _state(env, (GOALS[3][0] - GOAL_RADIUS - 0.01, 16.0), [0, 1, 2])})
    env.data.qvel[0] = 1.0  # sliding toward the last goal
    for _ in range(20):
        _, reward, terminated, truncated, info = env.step(np.zeros(8))
        if terminated:
            break
    assert terminated and not truncated and reward == 1.0 and info["is_success"]


@pytest.mark.parametrize(
    "reached", [[0, 0, -1, -1], [4, -1, -1, -1], [-1, 1, -1, -1]], ids=["twice", "unknown", "gap"]
)
def test_a_state_with_bad_goal_slots_is_refused(reached: list[int]) -> None:
    env = AntArenaEnv()
    state = _state(env, (8.0, 8.0), [])
    state[NQ + NV :] = reached
    with pytest.raises(ValueError, match="reached goals"):
        env.reset(options={"state": state})


def test_the_state_round_trips() -> None:
    env = AntArenaEnv()
    env.reset(seed=5)
    for _ in range(5):
        env.step(np.full(8, 0.3))
    state = env.get_state()
    other = AntArenaEnv()
    obs, _ = other.reset(options={"state": state})
    np.testing.assert_allclose(other.get_state(), state)
    np.testing.assert_allclose(obs, env._observation())
    with pytest.raises(ValueError, match="33 finite numbers"):
        other.reset(options={"state": [0.0] * 32})


def test_an_episode_is_cut_at_max_steps() -> None:
    env = AntArenaEnv(max_steps=3)
    env.reset(seed=0)
    results = [env.step(np.zeros(8)) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]


def test_the_expert_completes_a_fixed_seed_in_its_order() -> None:
    env = AntArenaEnv()
    mode = order_mode([1, 3, 2, 0])  # three sides of the square, no diagonal
    expert = AntExpert(mode, np.random.default_rng(0), dt=env.dt)
    obs, _ = env.reset(seed=1)
    expert.reset(obs)
    for _ in range(env.max_steps):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert terminated and info["reached"] == [1, 3, 2, 0] and info["mode"] == mode
    assert info["upright"]


def test_make_expert_draws_many_orders_and_is_seeded() -> None:
    env = AntArenaEnv()
    modes = {make_expert(env, np.random.default_rng(s)).mode for s in range(200)}
    assert len(modes) == len(ORDERS)
    a, b = make_expert(env, np.random.default_rng(7)), make_expert(env, np.random.default_rng(7))
    assert a.order == b.order


def test_metrics_and_outcomes_on_hand_made_episodes() -> None:
    def episode(reached: list[int], upright: bool = True) -> SimpleNamespace:
        info = {"n_reached": len(reached), "reached": reached, "upright": upright,
                "mode": order_mode(reached) if len(reached) == 4 else -1}  # fmt: skip
        return SimpleNamespace(final_info=info)

    episodes = [episode([0, 1, 2, 3]), episode([3, 2, 1, 0]), episode([1, 0], False), episode([])]
    metrics = ant_metrics(episodes)
    assert metrics["goals_mean"]["mean"] == pytest.approx(10 / 4)
    assert [metrics[f"p{k}"]["mean"] for k in range(1, 5)] == pytest.approx([0.75, 0.75, 0.5, 0.5])
    assert metrics["order_counts"] == {"0 > 1 > 2 > 3": 1, "3 > 2 > 1 > 0": 1}
    assert metrics["orders_seen"] == 2 and metrics["order_entropy_bits"] == pytest.approx(1.0)
    assert metrics["first_goal_counts"] == [1, 1, 0, 1]
    assert metrics["upright_rate"]["mean"] == pytest.approx(0.75)
    assert ant_outcome({"mode": order_mode([2, 0, 1, 3])}) == "2 > 0 > 1 > 3"
    assert ant_outcome({"mode": -1}) is None
    assert math.isclose(math.log2(len(ORDERS)), 4.585, abs_tol=1e-3)


def test_the_registry_makes_it() -> None:
    spec = get_spec("ant")
    env = make_env("ant", max_steps=5)
    assert isinstance(env, AntArenaEnv) and spec.fps == 20 and env.max_steps == 5
    assert spec.expert is not None and spec.main_metric == "goals_mean"


@pytest.mark.slow
def test_render_gives_an_image() -> None:
    env = AntArenaEnv(render_mode="rgb_array", render_size=32)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame is not None and frame.shape == (32, 32, 3) and frame.dtype == np.uint8
    assert frame.std() > 0


def test_commanded_corners_are_scored_in_order_from_the_start() -> None:
    from vqbet_cli.envs.ant.goals import command, commanded_goals, commanded_reached

    assert commanded_reached([2, 0], [2, 0, 1]) == 2
    assert commanded_reached([2, 0], [2, 1, 0]) == 1
    assert commanded_reached([2, 0], [0, 2]) == 0
    assert command({}, {"env_mode": order_mode([3, 1, 0, 2])}) == {"goals": [3, 1]}
    assert command({}, {"env_mode": -1}) is None
    for bad in ([], [0, 0], [4], [True], "01", [0, 1, 2, 3, 0]):
        with pytest.raises(ValueError, match="distinct corners"):
            commanded_goals({"goals": bad})
    env = AntArenaEnv()
    _, info = env.reset(options={"state": _state(env, GOALS[3], []), "goals": [3, 1]})
    assert info["commanded_reached"] == 1 and not info["commanded_success"]
    _, info = env.reset(options={"state": _state(env, GOALS[1], [3]), "goals": [3, 1]})
    assert info["commanded_reached"] == 2 and info["commanded_success"]


def test_sub_goals_mark_the_first_step_at_each_corner() -> None:
    from vqbet_cli.envs.ant.goals import corners_reached

    obs = np.zeros((6, OBS_DIM))
    obs[:, :2] = [(8, 8), (1, 0), (0.5, 0), (8, 8), (16, 15), (16, 16)]
    np.testing.assert_array_equal(corners_reached(obs), [0, 1, 0, 0, 1, 0])
    with pytest.raises(ValueError, match="37"):
        corners_reached(np.zeros((3, 5)))


def test_goal_metrics_on_hand_made_episodes() -> None:
    def episode(reached: list[int], ordered: int, commanded: int = 2) -> SimpleNamespace:
        info = {"n_reached": len(reached), "reached": reached, "mode": -1}
        info |= {"commanded_reached": ordered, "commanded_success": ordered == commanded}
        return SimpleNamespace(final_info=info)

    metrics = ant_metrics([episode([2, 0, 1], 2), episode([0, 2], 0), episode([2], 1)])
    assert metrics["goal_goals_mean"]["mean"] == pytest.approx(1.0)
    assert metrics["goal_success_rate"]["mean"] == pytest.approx(1 / 3)
    uncommanded = SimpleNamespace(final_info={})
    assert "goal_goals_mean" not in ant_metrics([episode([2], 1), uncommanded])
