from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from tests.robots.fakes import FakePolicy, FakeRobot, SlowPolicy
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.errors import UsageError
from vqbet_cli.robots.interface import check_policy_fits
from vqbet_cli.robots.loop import (
    DeployInterrupted,
    LoopConfig,
    run_deployment,
)
from vqbet_cli.robots.recording import STOP_REASONS, DeployRecording
from vqbet_cli.robots.safety import SafetyLimits
from vqbet_cli.robots.watchdog import Watchdog
from vqbet_cli.signals import sigterm_as_interrupt


class LoggedRecording(DeployRecording):
    """A recording that notes in the robot's event log when it is closed."""

    def __init__(self, out: Path, events: list[str]) -> None:
        super().__init__(out, env="fake", hz=100.0, force=False, attrs={})
        self.events = events

    def close(self) -> Path | None:
        self.events.append("recording closed")
        return super().close()


def _deploy(robot: FakeRobot, policy: FakePolicy, tmp_path: Path, **cfg: object):
    recording = LoggedRecording(tmp_path / "rec.zarr", robot.events)
    config = LoopConfig(**{"hz": 200.0, "watchdog_s": 1.0, **cfg})
    with robot:
        summary = run_deployment(robot, policy, config, recording)
    return summary, EpisodeStore.open(tmp_path / "rec.zarr")


def test_episodes_run_at_the_seeds_and_are_recorded(tmp_path: Path) -> None:
    robot, policy = FakeRobot(episode_steps=10), FakePolicy()
    summary, store = _deploy(robot, policy, tmp_path, episodes=2, seed=500)
    assert policy.keys == [500, 501]  # sampling streams keyed by episode seed, as in eval
    assert [e.n_steps for e in summary.episodes] == [10, 10]
    assert validate_store(tmp_path / "rec.zarr") == []
    assert store.n_episodes == 2 and store.n_steps == 20
    np.testing.assert_allclose(store.episode(0)["action"][:3], [[0, 0], [1, -1], [2, -2]])
    assert store.read("sent").all()
    assert list(store.meta("seed")) == [500, 501]
    report = summary.as_dict()
    assert report["steps"] == 20 and report["sent"] == 20
    assert report["period_ms"]["p50"] > 0


def test_limits_apply_before_sending_and_are_counted(tmp_path: Path) -> None:
    robot = FakeRobot(limits=SafetyLimits(high=3.0, low=-2.0), episode_steps=6)
    summary, store = _deploy(robot, FakePolicy(), tmp_path)
    sent = np.stack(robot.sent)
    assert sent.max() == 3.0 and sent.min() == -2.0
    assert summary.limit_activations == {"high:0": 2, "low:1": 3}
    np.testing.assert_allclose(store.read("policy_action")[5], [5, -5])
    np.testing.assert_allclose(store.read("action")[5], [3, -2])


def test_a_stalled_policy_makes_the_watchdog_stop_the_robot(tmp_path: Path) -> None:
    robot = FakeRobot()
    seen_during_stall: list[bool] = []

    def note(call: int) -> None:
        if call == 3:  # the stall has just ended: was the robot stopped meanwhile?
            seen_during_stall.append("stop" in robot.events)

    policy = SlowPolicy(lambda call: 0.6 if call == 3 else 0.0, on_call=note)
    summary, store = _deploy(robot, policy, tmp_path, hz=100.0, watchdog_s=0.2, max_steps=50)
    assert seen_during_stall == [True]
    assert summary.watchdog_fired and summary.stopped_by.startswith("watchdog")
    assert len(robot.sent) == 3  # nothing was sent after the stall
    assert store.n_episodes == 1 and store.n_steps == 3
    assert STOP_REASONS[int(store.meta("stop_reason")[0])] == "watchdog"


def test_ctrl_c_stops_the_robot_before_the_recording_closes(tmp_path: Path) -> None:
    robot = FakeRobot()

    def interrupt(call: int) -> None:
        if call == 5:
            raise KeyboardInterrupt

    policy = SlowPolicy(lambda call: 0.0, on_call=interrupt)
    with pytest.raises(DeployInterrupted) as caught:
        _deploy(robot, policy, tmp_path, max_steps=50)
    events = robot.events
    first_stop = events.index("stop")
    assert first_stop < events.index("recording closed")
    assert "send" not in events[first_stop:]
    assert caught.value.summary.recording == str(tmp_path / "rec.zarr")
    # The interrupted episode's 5 steps survive in a valid store.
    assert validate_store(tmp_path / "rec.zarr") == []
    store = EpisodeStore.open(tmp_path / "rec.zarr")
    assert store.n_steps == 5
    assert STOP_REASONS[int(store.meta("stop_reason")[0])] == "interrupted"


def test_sigterm_takes_the_ctrl_c_path(tmp_path: Path) -> None:
    robot = FakeRobot()

    def terminate(call: int) -> None:
        if call == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    policy = SlowPolicy(lambda call: 0.0, on_call=terminate)
    with sigterm_as_interrupt(), pytest.raises(DeployInterrupted):
        _deploy(robot, policy, tmp_path, max_steps=50)
    assert robot.events.index("stop") < robot.events.index("recording closed")
    assert signal.getsignal(signal.SIGTERM) is not None


def _late_at(calls: set[int]) -> SlowPolicy:
    return SlowPolicy(lambda call: 0.04 if call in calls else 0.0)


def test_deadline_miss_hold_resends_the_last_action(tmp_path: Path) -> None:
    robot = FakeRobot(episode_steps=6)
    summary, store = _deploy(robot, _late_at({2}), tmp_path, hz=50.0, deadline_s=0.02)
    late = store.read("late")
    assert list(np.flatnonzero(late)) == [2]
    np.testing.assert_allclose(store.read("action")[2], store.read("action")[1])
    assert store.read("sent").all() and summary.episodes[0].misses == 1


def test_deadline_miss_skip_sends_nothing(tmp_path: Path) -> None:
    robot = FakeRobot(episode_steps=6)
    summary, store = _deploy(
        robot, _late_at({2}), tmp_path, hz=50.0, deadline_s=0.02, on_miss="skip"
    )
    assert list(np.flatnonzero(~store.read("sent"))) == [2]
    assert len(robot.sent) == store.n_steps - 1


def test_deadline_miss_stop_after_k_in_a_row(tmp_path: Path) -> None:
    robot = FakeRobot()
    summary, store = _deploy(
        robot,
        _late_at({2, 3}),
        tmp_path,
        hz=50.0,
        deadline_s=0.02,
        on_miss="stop",
        max_misses=2,
        max_steps=50,
    )
    assert summary.stopped_by == "2 deadline misses in a row"
    assert store.n_steps == 3  # steps 0, 1 and the first late one, which was still sent
    assert STOP_REASONS[int(store.meta("stop_reason")[0])] == "deadline"


def test_nothing_is_sent_while_the_runstop_is_engaged(tmp_path: Path) -> None:
    robot = FakeRobot(episode_steps=4)

    def runstop(call: int) -> None:
        robot.runstop = call in (1, 2)

    policy = SlowPolicy(lambda call: 0.0, on_call=runstop)
    summary, store = _deploy(robot, policy, tmp_path, max_steps=6)
    assert list(store.read("sent")) == [True, False, False, True, True, True]
    assert summary.runstop_blocks == 2
    assert len(robot.sent) == 4


def test_dry_run_sends_nothing_but_limits_and_records(tmp_path: Path) -> None:
    robot = FakeRobot(limits=SafetyLimits(high=1.0))
    summary, store = _deploy(robot, FakePolicy(), tmp_path, dry_run=True, max_steps=4)
    assert robot.sent == []
    assert not store.read("sent").any()
    assert store.read("action").max() == 1.0
    assert summary.limit_activations["high:0"] == 2


def test_a_policy_that_does_not_fit_is_refused_before_anything_moves() -> None:
    robot = FakeRobot()

    class Wide(FakePolicy):
        obs_dim = 20

    with pytest.raises(UsageError, match="reads 20 observation numbers, the robot gives 2"):
        check_policy_fits(robot.spec, Wide())
    assert robot.sent == []


def test_non_finite_actions_stop_the_robot(tmp_path: Path) -> None:
    from vqbet_cli.errors import RobotError

    robot = FakeRobot()
    policy = FakePolicy(lambda i: (float("nan"), 0.0) if i == 2 else (0.0, 0.0))
    with pytest.raises(RobotError, match="non-finite"):
        _deploy(robot, policy, tmp_path, max_steps=10)
    assert len(robot.sent) == 2 and robot.events[-2:] == ["stop", "disconnect"]
    # The steps before the error are kept, marked as ended by an error.
    store = EpisodeStore.open(tmp_path / "rec.zarr")
    assert store.n_steps == 2
    assert STOP_REASONS[int(store.meta("stop_reason")[0])] == "error"


@pytest.mark.parametrize(
    ("cfg", "message"),
    [
        ({"seed": -1}, "--seed must be >= 0"),
        ({"watchdog_s": 0.0}, "--watchdog must be > 0"),
        ({"max_seconds": float("nan")}, "--max-seconds must be > 0"),
    ],
)
def test_loop_options_out_of_range_are_refused_by_their_option(
    cfg: dict[str, object], message: str
) -> None:
    with pytest.raises(UsageError, match=message):
        LoopConfig(**cfg).validate()


class SlowRecording(DeployRecording):
    """A recording on a slow disk: each episode takes longer to write than the watchdog."""

    def add_episode(self, steps, meta) -> None:
        time.sleep(0.5)
        super().add_episode(steps, meta)


def test_a_slow_recording_between_episodes_is_not_a_stall(tmp_path: Path) -> None:
    robot = FakeRobot(episode_steps=5)
    recording = SlowRecording(tmp_path / "rec.zarr", env="fake", hz=100.0, force=False, attrs={})
    config = LoopConfig(hz=100.0, episodes=3, watchdog_s=0.2)
    with robot:
        summary = run_deployment(robot, FakePolicy(), config, recording)
    assert summary.stopped_by is None and not summary.watchdog_fired
    store = EpisodeStore.open(tmp_path / "rec.zarr")
    assert list(store.lengths) == [5, 5, 5] and validate_store(tmp_path / "rec.zarr") == []


def test_the_watchdog_guards_only_while_armed() -> None:
    fired: list[bool] = []
    with Watchdog(0.05, lambda: fired.append(True)) as watchdog:
        time.sleep(0.2)  # not armed yet: silence is no stall
        assert not fired
        watchdog.arm()
        time.sleep(0.2)
        assert fired and watchdog.fired


def test_a_rehearsal_summarises_its_episodes_as_eval_does(tmp_path: Path) -> None:
    from vqbet_cli.evaluate.rollouts import summarise
    from vqbet_cli.robots.drivers import make_robot

    robot = make_robot("sim:blockpush")
    config = LoopConfig(hz=200.0, watchdog_s=5.0, episodes=2, seed=300, max_steps=4)
    with robot:
        summary = run_deployment(robot, FakePolicy(lambda i: (0.0, 0.0)), config)
    metrics = summary.as_dict()["env_metrics"]
    assert metrics == summarise("blockpush", [300, 301], robot.outcomes)
    # eval's metrics: the common ones, the outcome distribution, then the environment's.
    assert (metrics["episodes"], metrics["seed0"], metrics["mean_steps"]) == (2, 300, 4.0)
    assert {"success_rate", "outcomes", "entropy_bits", "p1", "p2", "mode_counts"} <= set(metrics)
