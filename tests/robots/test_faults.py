"""The fault matrix: each fault injected into `sim:pusht`, and for each what the robot
received, what was sent, what the recording holds, and how the run ended."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.errors import RobotError, UsageError
from vqbet_cli.robots.faults import parse_faults
from vqbet_cli.robots.loop import DeployInterrupted, LoopConfig, run_deployment
from vqbet_cli.robots.recorder import BackgroundRecording
from vqbet_cli.robots.recording import STOP_REASONS, RecordingError
from vqbet_cli.robots.safety import RobotConfig, SafetyLimits
from vqbet_cli.robots.sim import SimRobot
from vqbet_cli.signals import sigterm_as_interrupt

MAX_DELTA = 8.0  # per-step rate cap on the agent's target (pixels)
FAULT_AT = 9  # the reading the fault happens at: the 2nd step of the 3rd episode


class LoggedSim(SimRobot):
    """sim:pusht that notes, in order, each reading, command and stop it receives."""

    def __init__(self, faults: list[dict]) -> None:
        limits = SafetyLimits(max_delta=MAX_DELTA)
        super().__init__("pusht", RobotConfig(limits=limits, driver={"faults": faults}))
        self.events: list[str] = []
        self.sent: list[tuple[int, np.ndarray]] = []  # (episode seed, command)
        self.seed = -1

    def begin_episode(self, seed: int, goal: object = None) -> None:
        self.seed = seed
        super().begin_episode(seed, goal)

    def _read(self):
        self.events.append(f"read {self.faults.readings}")
        return super()._read()

    def _send(self, action: np.ndarray) -> None:
        super()._send(action)  # a fault raised here sends nothing
        self.events.append("send")
        self.sent.append((self.seed, action.copy()))

    def _stop(self) -> None:
        self.events.append("stop")


class WildPolicy:
    """Jumps across the whole table: every command needs the rate cap."""

    obs_dim, action_dim, env = 20, 2, "pusht"

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []
        self._rng = np.random.default_rng(0)

    def reset(self, batch_size: int = 1, keys=None) -> None:
        return None

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.seen.append(np.asarray(obs).copy())
        return self._rng.uniform(-200, 700, size=2)


@dataclass
class Outcome:
    robot: LoggedSim
    policy: WildPolicy
    error: BaseException | None
    store: EpisodeStore


def _deploy(tmp_path: Path, faults: list[dict], **cfg: object) -> Outcome:
    robot, policy = LoggedSim(faults), WildPolicy()
    config = LoopConfig(
        **{"hz": 100.0, "episodes": 4, "max_steps": 4, "watchdog_s": 0.4, "deadline_s": 1.0, **cfg}
    )
    recording = BackgroundRecording(
        tmp_path / "rec.zarr", env="pusht", hz=100.0, force=False, attrs={}
    )
    error: BaseException | None = None
    try:
        with sigterm_as_interrupt(), robot:
            run_deployment(robot, policy, config, recording)
    except (RobotError, RecordingError, DeployInterrupted) as exc:
        error = exc
    assert recording.closed
    assert validate_store(tmp_path / "rec.zarr") == []
    return Outcome(robot, policy, error, EpisodeStore.open(tmp_path / "rec.zarr"))


def _sent_within_limits(robot: LoggedSim) -> None:
    """Every command inside the table and within the rate cap of the previous one."""
    previous: dict[int, np.ndarray] = {}
    for seed, command in robot.sent:
        assert (command >= 0).all() and (command <= 512).all()
        if seed in previous:
            assert np.abs(command - previous[seed]).max() <= MAX_DELTA + 1e-9
        previous[seed] = command


def _after_fault(robot: LoggedSim, reading: int = FAULT_AT) -> list[str]:
    """The events from `reading` on, without the readings."""
    start = robot.events.index(f"read {reading}")
    return [e for e in robot.events[start:] if not e.startswith("read")]


def _reasons(store: EpisodeStore) -> list[str]:
    return [STOP_REASONS[int(r)] for r in store.meta("stop_reason")]


# fault, what ends the run (None: it completes), steps recorded in all, last episode's reason
MATRIX = [
    ({"kind": "raise", "at": FAULT_AT}, RobotError, 9, "error"),
    ({"kind": "raise", "at": FAULT_AT, "during": "send"}, RobotError, 9, "error"),
    ({"kind": "stall", "at": FAULT_AT, "seconds": 0.8}, "watchdog", 9, "watchdog"),
    ({"kind": "drop_frames", "at": FAULT_AT, "count": 2}, None, 16, "max_steps"),
    ({"kind": "drop_frames", "at": FAULT_AT, "count": 60}, "stale", 9 + 40, "stale"),
    ({"kind": "nan", "at": FAULT_AT}, "non-finite", 9, "bad_observation"),
    ({"kind": "runstop", "at": FAULT_AT, "count": 2}, None, 16, "max_steps"),
    ({"kind": "sigterm", "at": FAULT_AT}, DeployInterrupted, 9, "interrupted"),
    ({"kind": "kill_recorder", "at": FAULT_AT}, RecordingError, 9, "recorder"),
]


@pytest.mark.parametrize(
    ("fault", "ends", "recorded", "reason"), MATRIX, ids=[m[0]["kind"] for m in MATRIX]
)
def test_each_fault_stops_the_robot_first_and_keeps_every_step(
    tmp_path: Path, fault: dict, ends: object, recorded: int, reason: str
) -> None:
    # drop_frames for 60 readings: stopped after more than 40 stale in a row (max_stale).
    steps = 100 if fault.get("count") == 60 else 4
    outcome = _deploy(tmp_path, [fault], max_steps=steps, max_stale=40)
    robot, store = outcome.robot, outcome.store
    assert robot.faults.log == [(FAULT_AT, fault["kind"])]
    _sent_within_limits(robot)
    assert store.n_steps == recorded
    assert _reasons(store)[-1] == reason
    # A stream of stale readings is tolerated up to max_stale; the 41st stops the robot.
    after = _after_fault(robot, FAULT_AT + 40 if reason == "stale" else FAULT_AT)
    if ends is None:  # the run completes: 4 episodes of 4 steps
        assert outcome.error is None and store.n_episodes == 4
    elif isinstance(ends, str):  # a safety stop, reported in the summary
        assert isinstance(outcome.error, RobotError) or outcome.error is None
        assert after[0] == "stop" and "send" not in after
    else:
        assert isinstance(outcome.error, ends)
        assert after[0] == "stop" and "send" not in after
    # A NaN reading never reaches the policy.
    assert all(np.isfinite(obs).all() for obs in outcome.policy.seen)


def test_a_runstop_mid_step_refuses_the_command_and_stops_the_robot(tmp_path: Path) -> None:
    outcome = _deploy(tmp_path, [{"kind": "runstop", "at": FAULT_AT, "count": 2}])
    after = _after_fault(outcome.robot)
    assert after[0] == "stop"  # before the refused command's successor is sent
    sent = outcome.store.read("sent")
    assert not sent[FAULT_AT] and not sent[FAULT_AT + 1] and sent[FAULT_AT + 2]


def test_dropped_frames_are_marked_stale_in_the_recording(tmp_path: Path) -> None:
    outcome = _deploy(tmp_path, [{"kind": "drop_frames", "at": FAULT_AT, "count": 2}])
    stale = outcome.store.read("stale")
    assert list(np.flatnonzero(stale)) == [FAULT_AT, FAULT_AT + 1]
    obs = outcome.store.read("obs")
    np.testing.assert_array_equal(obs[FAULT_AT], obs[FAULT_AT - 1])


def test_a_killed_recorder_is_taken_over_without_losing_or_doubling_steps(
    tmp_path: Path,
) -> None:
    outcome = _deploy(tmp_path, [{"kind": "kill_recorder", "at": FAULT_AT}])
    assert "killed by SIGKILL" in str(outcome.error)
    store = outcome.store
    assert list(store.lengths) == [4, 4, 1]
    assert list(store.meta("seed")) == [100000, 100001, 100002]
    # The steps are the ones the robot took, in order: its commands as recorded.
    sent = [command for _, command in outcome.robot.sent]
    np.testing.assert_allclose(store.read("action"), np.stack(sent), rtol=0, atol=1e-3)


def test_bad_fault_schedules_are_refused() -> None:
    with pytest.raises(UsageError, match="unknown kind 'meteor'"):
        parse_faults([{"kind": "meteor", "at": 3}])
    with pytest.raises(UsageError, match="needs 'kind' and 'at'"):
        parse_faults([{"kind": "nan"}])
    with pytest.raises(UsageError, match="must be a list"):
        parse_faults({"kind": "nan", "at": 1})
    with pytest.raises(UsageError, match="at >= 0"):
        parse_faults([{"kind": "stall", "at": -1}])


def test_a_camera_that_drops_frames_repeats_its_last_frame(tmp_path: Path) -> None:
    from vqbet_cli.robots.recording import DeployRecording

    faults = [{"kind": "drop_frames", "at": 2, "count": 2}]
    robot = SimRobot("pusht", RobotConfig(driver={"camera": 32, "faults": faults}))
    assert robot.spec.cameras == {"scene": (32, 32, 3)}
    recording = DeployRecording(tmp_path / "r.zarr", env="pusht", hz=100, force=False, attrs={})
    with robot:
        run_deployment(robot, WildPolicy(), LoopConfig(hz=100.0, max_steps=6), recording)
    store = EpisodeStore.open(tmp_path / "r.zarr")
    frames = store.read("camera_scene")
    assert frames.shape == (6, 32, 32, 3) and frames.dtype == np.uint8
    assert list(np.flatnonzero(store.read("stale"))) == [2, 3]
    np.testing.assert_array_equal(frames[2], frames[1])
    np.testing.assert_array_equal(frames[3], frames[1])
    assert not np.array_equal(frames[4], frames[1])  # fresh frames again, the agent moved
    assert validate_store(tmp_path / "r.zarr") == []
