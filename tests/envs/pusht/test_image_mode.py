"""PushT's image observation mode: the recorded demos' 96x96 frame plus the agent position."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from vqbet_cli.envs.pusht.env import OBS_DIM, PushTEnv
from vqbet_cli.envs.pusht.geometry import WORLD_SIZE
from vqbet_cli.envs.pusht.render import render_pusht

# Mean abs difference (0..255 scale, over all pixels and channels) between the image
# observation after reset(options={"state": s}) and the recorded `img` row of that state, for
# 50 states spread evenly over the demos. Measured 0.616 (worst frame 0.72), the renderer's
# own difference from the demos (tests/envs/pusht/test_render.py); reset's 0.01 s settling
# step moves none of these states.
DEMO_MAX_MEAN_ABS_DIFF = 1.0

ACTIONS = np.random.default_rng(7).uniform(50.0, 450.0, size=(20, 2))


def _rollout(env: PushTEnv, seed: int) -> list:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for action in ACTIONS:
        out.append(env.step(action)[0])
    return out


def test_spaces_and_dtypes() -> None:
    env = PushTEnv(obs_mode="image")
    space = env.observation_space
    assert isinstance(space, gymnasium.spaces.Dict) and set(space.spaces) == {"img", "agent_pos"}
    img, pos = space["img"], space["agent_pos"]
    assert img.shape == (96, 96, 3) and img.dtype == np.uint8
    assert np.all(img.low == 0) and np.all(img.high == 255)
    assert pos.shape == (2,) and pos.dtype == np.float32
    assert np.all(pos.low == 0.0) and np.all(pos.high == WORLD_SIZE)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"img", "agent_pos"}
    assert obs["img"].shape == (96, 96, 3) and obs["img"].dtype == np.uint8
    assert obs["agent_pos"].shape == (2,) and obs["agent_pos"].dtype == np.float32
    assert space.contains(obs)
    for action in ACTIONS:
        obs, *_ = env.step(action)
        assert space.contains(obs)


def test_agent_at_the_action_space_corners_stays_in_the_space() -> None:
    env = PushTEnv(obs_mode="image")
    env.reset(options={"state": [256.0, 256.0, 100.0, 400.0, 0.0]})
    for corner in ([0.0, 0.0], [512.0, 512.0], [0.0, 512.0], [512.0, 0.0]):
        for _ in range(15):
            obs, *_ = env.step(corner)
            assert env.observation_space.contains(obs), obs["agent_pos"]


def test_image_size_sets_the_frame_size() -> None:
    env = PushTEnv(obs_mode="image", image_size=64)
    assert env.observation_space["img"].shape == (64, 64, 3)
    obs, _ = env.reset(seed=1)
    assert obs["img"].shape == (64, 64, 3)
    np.testing.assert_array_equal(
        obs["img"], render_pusht(env.sim.agent_pos, env.sim.block_pose, size=64)
    )


def test_gymnasium_env_checker_in_image_mode() -> None:
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(PushTEnv(obs_mode="image", render_mode="rgb_array"))
    # The checker's only remarks are about the action space's range and the missing spec.
    remarks = [str(w.message) for w in caught if "observation" in str(w.message).lower()]
    assert remarks == []


def test_frames_match_the_recorded_demo_frames(pusht_zarr: Path) -> None:
    zarr = pytest.importorskip("zarr")
    group = zarr.open_group(str(pusht_zarr), mode="r")
    states, frames = group["data/state"], group["data/img"]
    idx = np.linspace(0, states.shape[0] - 1, 50).astype(int)
    states = states.get_orthogonal_selection((idx,))
    frames = frames.get_orthogonal_selection((idx,))
    env = PushTEnv(obs_mode="image")
    diffs = []
    for state, frame in zip(states, frames, strict=True):
        obs, _ = env.reset(options={"state": state})
        np.testing.assert_allclose(obs["agent_pos"], state[:2], atol=1e-3)
        diffs.append(float(np.abs(obs["img"].astype(np.float32) - frame).mean()))
    assert float(np.mean(diffs)) < DEMO_MAX_MEAN_ABS_DIFF, diffs


def test_step_frames_show_the_state_after_the_step() -> None:
    env = PushTEnv(obs_mode="image")
    env.reset(options={"state": [256.0, 150.0, 256.0, 200.0, 0.0]})
    for _ in range(5):
        obs, *_ = env.step([256.0, 260.0])
        np.testing.assert_array_equal(
            obs["img"], render_pusht(env.sim.agent_pos, env.sim.block_pose, size=96)
        )


def test_same_seed_same_observation_in_both_modes() -> None:
    first = _rollout(PushTEnv(obs_mode="image"), seed=4)
    again = _rollout(PushTEnv(obs_mode="image"), seed=4)
    keypoints = _rollout(PushTEnv(), seed=4)
    for a, b, k in zip(first, again, keypoints, strict=True):
        np.testing.assert_array_equal(a["img"], b["img"])
        np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])
        np.testing.assert_array_equal(a["agent_pos"], k[-2:])
    other, _ = PushTEnv(obs_mode="image").reset(seed=5)
    assert not np.array_equal(first[0]["img"], other["img"])


def test_reset_from_a_state_gives_the_state_in_both_modes() -> None:
    state = [120.0, 400.0, 300.0, 150.0, 0.4]
    image_obs, image_info = PushTEnv(obs_mode="image").reset(options={"state": state})
    kp_obs, kp_info = PushTEnv().reset(options={"state": state})
    np.testing.assert_array_equal(image_obs["agent_pos"], kp_obs[-2:])
    np.testing.assert_array_equal(image_info["block_pose"], kp_info["block_pose"])
    np.testing.assert_array_equal(image_obs["img"], render_pusht(state[:2], state[2:]))


@pytest.mark.parametrize("obs_mode", ["pixels", "Image", "", None, 1])
def test_unknown_obs_mode_is_refused(obs_mode: object) -> None:
    with pytest.raises(
        ValueError, match=r"obs_mode must be one of keypoints, image, two-camera, not "
    ):
        PushTEnv(obs_mode=obs_mode)  # type: ignore[arg-type]


@pytest.mark.parametrize("image_size", [0, -96, 96.0, 96.5, "96", True, None])
def test_bad_image_size_is_refused(image_size: object) -> None:
    with pytest.raises(ValueError, match=r"image_size must be a positive integer, not "):
        PushTEnv(obs_mode="image", image_size=image_size)  # type: ignore[arg-type]


def test_numpy_integer_image_size_is_accepted() -> None:
    assert PushTEnv(obs_mode="image", image_size=np.int64(48)).image_size == 48


def test_keypoint_mode_is_the_default_and_unchanged() -> None:
    default, explicit = PushTEnv(), PushTEnv(obs_mode="keypoints")
    assert default.obs_mode == "keypoints"
    expected = gymnasium.spaces.Box(-64.0, WORLD_SIZE + 64.0, shape=(OBS_DIM,), dtype=np.float32)
    assert default.observation_space == expected == explicit.observation_space
    for a, b in zip(_rollout(default, seed=2), _rollout(explicit, seed=2), strict=True):
        assert a.shape == (OBS_DIM,) and a.dtype == np.float32
        np.testing.assert_array_equal(a, b)


def test_render_in_keypoint_mode() -> None:
    env = PushTEnv(render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    assert frame.shape == (96, 96, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, render_pusht(env.sim.agent_pos, env.sim.block_pose))


def test_render_in_image_mode() -> None:
    env = PushTEnv(obs_mode="image", render_mode="rgb_array")
    obs, _ = env.reset(seed=1)
    frame = env.render()
    np.testing.assert_array_equal(frame, obs["img"])
    # The observation and the rendered frame are separate arrays.
    frame[:] = 0
    obs["img"][:] = 0
    np.testing.assert_array_equal(env.render(), render_pusht(env.sim.agent_pos, env.sim.block_pose))
    obs, *_ = env.step([300.0, 300.0])
    np.testing.assert_array_equal(env.render(), obs["img"])
    # A state changed after the last observation is drawn afresh.
    env.sim.set_state([60.0, 60.0, 256.0, 256.0, 0.0])
    np.testing.assert_array_equal(env.render(), render_pusht((60.0, 60.0), env.sim.block_pose))

    big = PushTEnv(obs_mode="image", render_mode="rgb_array", render_size=128)
    obs, _ = big.reset(seed=1)
    assert obs["img"].shape == (96, 96, 3) and big.render().shape == (128, 128, 3)
    assert PushTEnv(obs_mode="image").render() is None
