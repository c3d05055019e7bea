from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.errors import UnknownNameError, UsageError
from vqbet_cli.evaluate.rollouts import run_episodes
from vqbet_cli.robots.drivers import make_robot
from vqbet_cli.robots.loop import LoopConfig, run_deployment
from vqbet_cli.robots.recording import DeployRecording
from vqbet_cli.robots.safety import RobotConfig


def _sim(**driver: float):
    from vqbet_cli.robots.sim import SimRobot

    return SimRobot("pusht", RobotConfig(driver=dict(driver)))


def test_a_registered_env_is_a_robot_with_its_action_space_as_limits() -> None:
    robot = make_robot("sim:pusht")
    assert robot.spec.state_dim == 20 and robot.spec.action_dim == 2
    assert robot.spec.env == "pusht"
    np.testing.assert_allclose(robot.limiter.low, [0, 0])
    np.testing.assert_allclose(robot.limiter.high, [512, 512])
    with pytest.raises(UnknownNameError, match="sim:pusht"):
        make_robot("sim:nowhere")
    with pytest.raises(UnknownNameError, match="unknown robot"):
        make_robot("r2d2")


def test_deploying_in_sim_takes_the_actions_eval_takes(tmp_path: Path) -> None:
    """Same seeds, same sampling streams: the loop adds timing and limits, not behaviour."""
    policy = load_policy("zoo:pusht")
    reference = run_episodes(policy, "pusht", [100000], record=True)[0]
    robot = make_robot("sim:pusht")
    recording = DeployRecording(tmp_path / "rec.zarr", env="pusht", hz=200, force=False, attrs={})
    # A generous deadline: on a busy machine a held (late) action would differ from eval's.
    cfg = LoopConfig(hz=200.0, max_steps=25, deadline_s=1.0, watchdog_s=5.0)
    with robot:
        run_deployment(robot, policy, cfg, recording)
    from vqbet_cli.data.store import EpisodeStore

    store = EpisodeStore.open(tmp_path / "rec.zarr")
    np.testing.assert_allclose(
        store.read("action"), np.stack(reference.actions[:25]), rtol=0, atol=1e-4
    )


def _readings(robot, actions: np.ndarray) -> list:
    """The observation before each action, from an episode of seed 3."""
    robot.connect()
    robot.begin_episode(3)
    seen = []
    for action in actions:
        seen.append(robot.get_observation())
        robot.send_action(action)
    return seen


ACTIONS = np.linspace([200.0, 200.0], [300.0, 260.0], 6)


def _states(robot, actions: np.ndarray) -> list[np.ndarray]:
    return [obs.state for obs in _readings(robot, actions)]


def test_observation_delay_shows_the_past() -> None:
    now = _states(_sim(), ACTIONS)
    late = _states(_sim(obs_delay_steps=2), ACTIONS)
    for t in range(len(ACTIONS)):
        np.testing.assert_array_equal(late[t], now[max(0, t - 2)])


def test_dropped_frames_repeat_the_last_reading_reproducibly() -> None:
    readings = _readings(_sim(drop_rate=0.5), ACTIONS)
    stale = [obs.stale for obs in readings]
    assert any(stale) and not all(stale)
    for before, obs in zip(readings, readings[1:], strict=False):
        if obs.stale:
            np.testing.assert_array_equal(obs.state, before.state)
    assert [obs.stale for obs in _readings(_sim(drop_rate=0.5), ACTIONS)] == stale


def test_actuation_noise_moves_the_scene_differently_but_reproducibly() -> None:
    clean = _states(_sim(), ACTIONS)
    noisy = _states(_sim(actuation_noise=5.0), ACTIONS)
    noisy_again = _states(_sim(actuation_noise=5.0), ACTIONS)
    assert not np.allclose(clean[-1], noisy[-1])
    np.testing.assert_array_equal(noisy[-1], noisy_again[-1])


def test_unknown_or_bad_sim_options_are_refused() -> None:
    with pytest.raises(UsageError, match="unknown sim options"):
        _sim(latency=3)
    with pytest.raises(UsageError):
        _sim(drop_rate=1.5)


def test_a_camera_env_is_a_robot_of_named_parts_whose_frames_can_lag() -> None:
    from vqbet_cli.envs.registry import make_env
    from vqbet_cli.robots.sim import SimRobot

    robot = SimRobot("pusht-image", RobotConfig(driver={"camera_delay_steps": 2}))
    assert robot.spec.observation == {"agent_pos": (2,), "img": (96, 96, 3)}
    reference = make_env("pusht-image")
    robot.connect()
    robot.begin_episode(5)
    frames = [reference.reset(seed=5)[0]]
    actions = [np.array([200.0 + 20 * k, 300.0]) for k in range(4)]
    seen = []
    for action in actions:
        seen.append(robot.get_observation().values)
        robot.send_action(action)
        frames.append(reference.step(action)[0])
    seen.append(robot.get_observation().values)
    for step, values in enumerate(seen):
        # The state is current; the frame is two control steps old (the first one repeats).
        np.testing.assert_array_equal(values["agent_pos"], frames[step]["agent_pos"])
        np.testing.assert_array_equal(values["img"], frames[max(0, step - 2)]["img"])
    assert not np.array_equal(seen[4]["img"], frames[4]["img"])
    robot.disconnect()


def test_deploying_a_camera_policy_in_sim_takes_the_actions_eval_takes(tmp_path: Path) -> None:
    """A policy over frames and the agent position: the same actions in the control loop
    as in `vqbet eval`'s rollouts, and the recording holds the frames it saw."""
    import torch

    from vqbet_cli.config import BCConfig, ObservationConfig
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.models.methods import FitData, build_model, get_method
    from vqbet_cli.models.policy import Policy
    from vqbet_cli.models.vision import EncoderConfig

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    observation = ObservationConfig(
        cameras=["img"],
        state=["agent_pos"],
        encoder=EncoderConfig(feature_dim=8, crop=88, channels=(4, 8, 8, 8)),
    )
    fit = FitData(
        obs=rng.uniform(50, 450, (64, 2)).astype(np.float32),
        actions=rng.uniform(50, 450, (64, 2)).astype(np.float32),
        chunks=rng.uniform(50, 450, (64, 2, 2)).astype(np.float32),
    )
    method = get_method("bc")
    cfg = method.checked(BCConfig(obs_window=2, chunk=2, hidden=16, layers=1))
    model = build_model(method, cfg, observation, 2, 2, fit, None)
    policy = Policy(model, {"env": "pusht-image"})
    reference = run_episodes(policy, "pusht-image", [100000], record=("actions",))[0]
    robot = make_robot("sim:pusht-image")
    recording = DeployRecording(
        tmp_path / "rec.zarr", env="pusht-image", hz=200, force=False, attrs={}
    )
    cfg_loop = LoopConfig(hz=200.0, max_steps=12, deadline_s=1.0, watchdog_s=5.0)
    with robot:
        run_deployment(robot, policy, cfg_loop, recording)
    store = EpisodeStore.open(tmp_path / "rec.zarr")
    np.testing.assert_allclose(
        store.read("action"), np.stack(reference.actions[:12]), rtol=0, atol=1e-4
    )
    assert store.read("img").shape == (12, 96, 96, 3) and "img" in store.role("image")
