from __future__ import annotations

import math
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import zarr

from vqbet_cli.envs.pusht.env import (
    GOAL_POSE,
    MAX_STEPS,
    PushTEnv,
    block_keypoints,
    coverage,
    keypoints_from_states,
    legacy_seed_state,
)

# Recorded frames whose stored keypoints disagree with their own stored state by 0.1-2.2 px
# (a property of the recording, not of this environment): listed, not hidden.
DISAGREEING_KEYPOINT_FRAMES = [
    5237,
    5425,
    5426,
    5427,
    5428,
    5429,
    6235,
    6236,
    6237,
    6238,
    7842,
    7945,
    7946,
    7947,
    7948,
    10670,
    10729,
    10730,
    10731,
    10732,
    11219,
    12473,
    12955,
    12956,
    14328,
    14329,
    14330,
    15473,
    15474,
    15475,
    16975,
    17378,
    17500,
    17501,
    17502,
    17503,
    18289,
    18290,
    18291,
    18292,
    19135,
    19136,
    21688,
    21689,
    21690,
    22377,
    22378,
    22484,
    22485,
    22486,
    22972,
    22973,
    23064,
    23837,
    23838,
    23839,
    23840,
    24892,
    24893,
    24894,
    24895,
    25601,
]


def test_keypoints_from_recorded_states_match_recorded_keypoints(pusht_zarr: Path) -> None:
    root = zarr.open_group(str(pusht_zarr), mode="r")
    states, recorded = root["data/state"][:], root["data/keypoint"][:]
    error = np.linalg.norm(keypoints_from_states(states) - recorded, axis=-1).max(axis=-1)
    assert len(error) == 25650
    assert np.median(error) < 0.05
    assert np.mean(error < 0.1) >= 0.995
    assert np.flatnonzero(error >= 0.1).tolist() == DISAGREEING_KEYPOINT_FRAMES
    assert error.max() < 2.3


def test_observation_is_keypoints_then_agent(pusht_zarr: Path) -> None:
    root = zarr.open_group(str(pusht_zarr), mode="r")
    state = root["data/state"][10]
    env = PushTEnv()
    obs, info = env.reset(options={"state": state})
    assert obs.shape == (20,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[:18].reshape(9, 2), root["data/keypoint"][10], atol=0.1)
    np.testing.assert_allclose(obs[18:], state[:2], atol=1e-4)
    np.testing.assert_allclose(info["block_pose"], state[2:], atol=1e-3)


def test_seed_reset_follows_the_legacy_random_sequence() -> None:
    rs = np.random.RandomState(seed=5)
    expected = [
        rs.randint(50, 450),
        rs.randint(50, 450),
        rs.randint(100, 400),
        rs.randint(100, 400),
        rs.randn() * 2 * np.pi - np.pi,
    ]
    np.testing.assert_array_equal(legacy_seed_state(5), expected)
    a, _ = PushTEnv().reset(seed=5)
    b, _ = PushTEnv().reset(seed=5)
    c, _ = PushTEnv().reset(seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_same_actions_same_trajectory() -> None:
    def run() -> np.ndarray:
        env = PushTEnv()
        env.reset(seed=3)
        return np.array([env.step([200.0 + t, 300.0])[0] for t in range(20)])

    np.testing.assert_array_equal(run(), run())


def test_goal_pose_has_full_coverage_and_far_pose_none() -> None:
    assert coverage(GOAL_POSE) == pytest.approx(1.0)
    assert coverage((60.0, 60.0, 0.0)) == 0.0
    assert 0.0 < coverage((266.0, 256.0, math.pi / 4)) < 1.0


def test_success_terminates_and_the_limit_truncates() -> None:
    env = PushTEnv()
    env.reset(options={"state": [50.0, 50.0, *GOAL_POSE]})
    _, reward, terminated, truncated, info = env.step([50.0, 50.0])
    assert terminated and not truncated and info["is_success"] and reward == 1.0
    env.reset(options={"state": [50.0, 50.0, 100.0, 400.0, 0.0]})
    for _ in range(MAX_STEPS - 1):
        assert not env.step([50.0, 50.0])[3]
    assert env.step([50.0, 50.0])[3]


def test_agent_moves_towards_its_target() -> None:
    env = PushTEnv()
    env.reset(options={"state": [100.0, 100.0, 400.0, 400.0, 0.0]})
    for _ in range(10):
        obs, *_ = env.step([150.0, 100.0])
    assert obs[18] == pytest.approx(150.0, abs=2.0) and obs[19] == pytest.approx(100.0, abs=1.0)


def test_pushing_moves_the_block() -> None:
    env = PushTEnv()
    env.reset(options={"state": [256.0, 150.0, 256.0, 200.0, 0.0]})
    for _ in range(10):
        *_, info = env.step([256.0, 260.0])
    assert info["block_pose"][1] > 210.0


@pytest.mark.parametrize("action", [[1.0], [np.nan, 2.0]])
def test_bad_actions_are_refused(action: list[float]) -> None:
    env = PushTEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(action)


def test_keypoints_rotate_with_the_block() -> None:
    a = block_keypoints((0.0, 0.0, 0.0))
    b = block_keypoints((10.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(b, np.stack([10 - a[:, 1], a[:, 0]], axis=1), atol=1e-9)


def test_gymnasium_make_and_env_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    import vqbet_cli.envs  # noqa: F401  (registers the environments)

    env = gymnasium.make("vqbet/PushT-v0", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    frame = env.render()
    assert frame.shape == (96, 96, 3) and frame.dtype == np.uint8


def test_rendering_sizes() -> None:
    env = PushTEnv(render_mode="rgb_array", render_size=256)
    env.reset(seed=1)
    assert env.render().shape == (256, 256, 3)
    assert PushTEnv().render() is None
