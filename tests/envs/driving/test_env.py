"""Driving: seeded resets, the token layout, the ending rules on hand-made states, the
expert on fixed seeds, the metrics, and refused actions."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("highway_env")

from vqbet_cli.envs.driving import tokens  # noqa: E402
from vqbet_cli.envs.driving.env import EXITS, DrivingEnv, commanded_mission  # noqa: E402
from vqbet_cli.envs.driving.metrics import driving_metrics, driving_outcome  # noqa: E402
from vqbet_cli.envs.registry import get_spec  # noqa: E402


def _drive(env: DrivingEnv, seed: int, mission: str | None = None) -> dict:
    options = {"mission": mission} if mission else None
    env.reset(seed=seed, options=options)
    while True:
        _, _, terminated, truncated, info = env.step(env.expert_plan())
        if terminated or truncated:
            return info


def test_reset_by_seed_is_reproducible() -> None:
    env = DrivingEnv()
    a, info = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (tokens.OBS_DIM,) and a.dtype == np.float32
    assert not np.array_equal(a, c)
    assert a[: tokens.MISSION_WIDTH].sum() == 1.0
    assert info["mission"] == tokens.MISSIONS[int(tokens.mission_of(a))]


def test_the_observation_follows_the_token_layout() -> None:
    env = DrivingEnv()
    obs, _ = env.reset(seed=1)
    slots = tokens.object_slots(obs)
    present = slots[:, 0] > 0.5
    # Objects fill the first slots, nearest first; the empty slots are all zeros.
    assert present.sum() == len(env.objects())
    assert not present[present.sum() :].any() and not slots[~present].any()
    distances = np.hypot(slots[present, 16], slots[present, 17])
    assert np.all(np.diff(distances) >= 0)
    assert np.all(slots[present, 1 + tokens.CAR] == 1.0)
    # The constant-velocity future: position + t * velocity at 0.5 .. 3 s.
    first = slots[0]
    future = first[20:].reshape(tokens.PLAN_STEPS, 2)
    np.testing.assert_allclose(future[-1], first[16:18] + 3.0 * first[18:20], atol=1e-4)


def test_ego_frame_round_trip() -> None:
    origin, heading = np.array([3.0, -2.0]), 0.7
    points = np.array([[1.0, 2.0], [-4.0, 0.5]])
    local = tokens.to_ego(points, origin, heading)
    np.testing.assert_allclose(tokens.to_world(local, origin, heading), points)
    ahead = tokens.to_ego(origin + [np.cos(heading), np.sin(heading)], origin, heading)
    np.testing.assert_allclose(ahead, [1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("mission", ["left", "straight", "right"])
def test_the_expert_leaves_by_the_commanded_exit(mission: str) -> None:
    info = _drive(DrivingEnv(), seed=3, mission=mission)
    assert info["is_success"] and info["exit"] == mission and not info["crashed"]
    assert info["mode"] == tokens.MISSIONS.index(mission)


def test_leaving_by_another_exit_fails_and_a_crash_ends_the_episode() -> None:
    env = DrivingEnv()
    env.reset(seed=3, options={"mission": "left"})
    env._end = "exit:right"  # the exit rule's outcome, set by hand
    info = env._info()
    assert info["exit"] == "right" and not info["is_success"] and info["mode"] == 2
    env.reset(seed=3, options={"mission": "left"})
    env.ego.crashed = True
    _, _, terminated, _, info = env.step(env.expert_plan())
    assert terminated and info["crashed"] and not info["is_success"]


def test_a_plan_off_the_road_ends_the_episode() -> None:
    env = DrivingEnv()
    env.reset(seed=4)
    sideways = np.tile([0.0, 8.0], tokens.PLAN_STEPS)  # 8 m to the left, at once
    for _ in range(6):
        _, _, terminated, _, info = env.step(sideways)
        if terminated:
            break
    assert terminated and (info["off_road"] or info["crashed"]) and not info["is_success"]


@pytest.mark.parametrize("action", [[np.nan] * 12, [0.0] * 11, [0.0] * 13, [[0.0] * 12]])
def test_bad_actions_are_refused_with_a_clear_error(action) -> None:
    env = DrivingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="plan of 12 finite numbers"):
        env.step(action)


def test_missions_are_commanded_by_name_or_index() -> None:
    assert commanded_mission("right") == 2 and commanded_mission(0) == 0
    for bad in ("north", 3, True, 1.0):
        with pytest.raises(ValueError, match="a mission is one of|unknown mission"):
            commanded_mission(bad)
    assert set(EXITS) == set(tokens.MISSIONS)


def test_metrics_and_outcomes_on_hand_made_episodes() -> None:
    def episode(**info):
        return SimpleNamespace(final_info={"time_s": 10.0, "mode": -1, **info})

    episodes = [
        episode(is_success=True, mode=0, time_s=8.0),
        episode(is_success=True, mode=2, time_s=12.0),
        episode(is_success=False, crashed=True),
        episode(is_success=False, mode=1),
    ]
    metrics = driving_metrics(episodes)
    assert metrics["success_rate"]["mean"] == 0.5
    assert metrics["crash_rate"]["mean"] == 0.25
    assert metrics["wrong_exit_rate"]["mean"] == 0.25
    assert metrics["time_to_complete_s"]["mean"] == 10.0
    assert metrics["exit_counts"] == {"left": 1, "straight": 1, "right": 1}
    assert driving_outcome({"mode": 0}) == "left" and driving_outcome({"mode": -1}) is None


def test_the_registry_entry() -> None:
    spec = get_spec("driving")
    assert spec.main_metric == "success_rate" and spec.fps == 2
    assert isinstance(spec.make(), DrivingEnv)
