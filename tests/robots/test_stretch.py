"""The Stretch driver against a test double of `stretch_body` (no hardware, no package)."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.errors import RobotError
from vqbet_cli.robots.drivers import make_robot
from vqbet_cli.robots.stretch import StretchRobot


class _Joint:
    def __init__(self, log: list, name: str, pos: float) -> None:
        self.log, self.name, self.status = log, name, {"pos": pos}

    def move_to(self, x: float, **kw: float) -> None:
        self.log.append((self.name, "move_to", round(x, 6), kw))


class _Base:
    def __init__(self, log: list) -> None:
        self.log, self.status = log, {"x": 0.0, "y": 0.0, "theta": 0.0}

    def translate_by(self, x: float, **kw: float) -> None:
        self.log.append(("base", "translate_by", round(x, 6), kw))

    def set_velocity(self, v: float, w: float) -> None:
        self.log.append(("base", "set_velocity", v, w))


class _EndOfArm:
    def __init__(self, log: list) -> None:
        self.log = log
        self.status = {"wrist_yaw": {"pos": 0.0}, "stretch_gripper": {"pos_pct": 0.0}}

    def move_to(self, joint: str, x: float, **kw: float) -> None:
        self.log.append((joint, "move_to", round(x, 6), kw))


class FakeStretch:
    """Stands in for `stretch_body.robot.Robot`; every command lands in `log`."""

    started = True
    homed = True
    instances: list[FakeStretch] = []

    def __init__(self) -> None:
        self.log: list = []
        self.lift = _Joint(self.log, "lift", 0.6)
        self.arm = _Joint(self.log, "arm", 0.2)
        self.base = _Base(self.log)
        self.end_of_arm = _EndOfArm(self.log)
        self.pimu = types.SimpleNamespace(status={"runstop_event": False})
        FakeStretch.instances.append(self)

    def startup(self) -> bool:
        return self.started

    def is_homed(self) -> bool:
        return self.homed

    def push_command(self) -> None:
        self.log.append(("robot", "push_command"))

    def stop(self) -> None:
        self.log.append(("robot", "stop"))


@pytest.fixture
def fake_stretch(monkeypatch: pytest.MonkeyPatch) -> type[FakeStretch]:
    package = types.ModuleType("stretch_body")
    module = types.ModuleType("stretch_body.robot")
    module.Robot = FakeStretch  # type: ignore[attr-defined]
    package.robot = module  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "stretch_body", package)
    monkeypatch.setitem(sys.modules, "stretch_body.robot", module)
    monkeypatch.setattr(FakeStretch, "instances", [])
    monkeypatch.setattr(FakeStretch, "started", True)
    monkeypatch.setattr(FakeStretch, "homed", True)
    return FakeStretch


def _connected() -> tuple[StretchRobot, FakeStretch]:
    robot = make_robot("stretch")
    robot.connect()
    robot.begin_episode(0)
    return robot, FakeStretch.instances[-1]


def _commands(hw: FakeStretch) -> dict[str, tuple]:
    return {entry[0]: entry for entry in hw.log if entry[1] in ("move_to", "translate_by")}


def test_action_maps_to_base_arm_lift_wrist_and_gripper(fake_stretch) -> None:
    robot, hw = _connected()
    applied, hits = robot.send_action(np.array([0.01, 0.015, -0.02, 0.05, 1.0]))
    assert hits == []
    np.testing.assert_allclose(applied, [0.01, 0.015, -0.02, 0.05, 1.0])
    cmd = _commands(hw)
    assert cmd["base"][2] == 0.01 and cmd["base"][3] == {"v_m": 0.05}
    assert cmd["arm"][2] == pytest.approx(0.2 - 0.015)  # the arm reaches along -y
    assert cmd["lift"][2] == pytest.approx(0.58)
    assert cmd["wrist_yaw"][2] == pytest.approx(0.05)
    assert cmd["stretch_gripper"][2] == 50.0  # fully open
    assert hw.log[-1] == ("robot", "push_command")


@pytest.mark.parametrize(
    ("action", "hit", "index", "expected"),
    [
        ([0.2, 0, 0, 0, 0.5], "max_step:dx", 0, 0.02),
        ([0, -0.3, 0, 0, 0.5], "max_step:dy", 1, -0.02),
        ([0, 0, 0.3, 0, 0.5], "max_step:dz", 2, 0.02),
        ([0, 0, 0, -2.0, 0.5], "max_step:dyaw", 3, -0.1),
        ([0, 0, 0, 0, 1.7], "high:gripper", 4, 1.0),
        ([0, 0, 0, 0, -0.5], "low:gripper", 4, 0.0),
    ],
)
def test_every_per_step_clamp(fake_stretch, action, hit, index, expected) -> None:
    robot, _ = _connected()
    applied, hits = robot.send_action(np.array(action, dtype=float))
    assert hit in hits
    assert applied[index] == pytest.approx(expected)


@pytest.mark.parametrize(
    ("joint", "pos", "action", "hit", "target"),
    [
        ("lift", 1.04, [0, 0, 0.02, 0, 0.5], "joint:lift", 1.05),
        ("lift", 0.21, [0, 0, -0.02, 0, 0.5], "joint:lift", 0.2),
        ("arm", 0.49, [0, -0.02, 0, 0, 0.5], "joint:arm", 0.5),
        ("arm", 0.005, [0, 0.02, 0, 0, 0.5], "joint:arm", 0.0),
        ("wrist_yaw", 2.95, [0, 0, 0, 0.1, 0.5], "joint:wrist_yaw", 3.0),
    ],
)
def test_joint_targets_stay_in_range(fake_stretch, joint, pos, action, hit, target) -> None:
    robot, hw = _connected()
    if joint == "wrist_yaw":
        hw.end_of_arm.status["wrist_yaw"]["pos"] = pos
    else:
        getattr(hw, joint).status["pos"] = pos
    _, hits = robot.send_action(np.array(action, dtype=float))
    assert hit in hits
    assert _commands(hw)[joint][2] == pytest.approx(target)


def test_base_travel_is_bounded_but_it_may_drive_back(fake_stretch) -> None:
    robot, hw = _connected()
    hw.base.status["x"] = 0.49
    _, hits = robot.send_action(np.array([0.02, 0, 0, 0, 0.5]))
    assert "workspace:base" in hits
    assert _commands(hw)["base"][2] == pytest.approx(0.01)
    hw.log.clear()
    hw.base.status["x"] = 0.6  # already outside (e.g. pushed): only moving back is allowed
    applied, hits = robot.send_action(np.array([0.02, 0, 0, 0, 0.5]))
    assert applied[0] == 0.0 and "base" not in _commands(hw)
    applied, hits = robot.send_action(np.array([-0.02, 0, 0, 0, 0.5]))
    assert applied[0] == pytest.approx(-0.02) and "workspace:base" not in hits


def test_the_runstop_blocks_every_command(fake_stretch) -> None:
    robot, hw = _connected()
    hw.pimu.status["runstop_event"] = True
    applied, _ = robot.send_action(np.array([0.01, 0, 0, 0, 0.5]))
    assert applied is None and robot.runstop_blocks == 1
    assert _commands(hw) == {} and ("robot", "push_command") not in hw.log


def test_stop_holds_the_joints_and_disconnect_shuts_down(fake_stretch) -> None:
    with make_robot("stretch") as robot:
        hw = FakeStretch.instances[-1]
        robot.stop()
        assert ("base", "set_velocity", 0.0, 0.0) in hw.log
        assert _commands(hw)["lift"][2] == 0.6
    assert hw.log[-1] == ("robot", "stop")


def test_refuses_hardware_that_did_not_start_or_is_not_homed(fake_stretch) -> None:
    fake_stretch.started = False
    with pytest.raises(RobotError, match="did not start"):
        make_robot("stretch").connect()
    fake_stretch.started, fake_stretch.homed = True, False
    with pytest.raises(RobotError, match="not homed"):
        make_robot("stretch").connect()
    assert all(not any(e[1] == "move_to" for e in hw.log) for hw in FakeStretch.instances)


def _failing_import(monkeypatch: pytest.MonkeyPatch, error: BaseException) -> None:
    import importlib

    real = importlib.import_module

    def fake(name: str, *args: object):
        if name.startswith("stretch_body"):
            raise error
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", fake)


@pytest.mark.parametrize(
    ("error", "message"),
    [
        (
            ModuleNotFoundError("No module named 'stretch_body'", name="stretch_body"),
            r"pip install 'vqbet-cli\[stretch\]'",
        ),
        (
            ModuleNotFoundError("No module named 'pyrealsense2'", name="pyrealsense2"),
            "dependency 'pyrealsense2' is missing",
        ),
        (KeyError("HELLO_FLEET_PATH"), "no fleet configuration"),
        (SystemExit(1), "fleet configuration files"),
        (OSError("libusb-1.0.so: cannot open"), "failed to load"),
    ],
)
def test_missing_pieces_are_named(monkeypatch: pytest.MonkeyPatch, error, message) -> None:
    _failing_import(monkeypatch, error)
    with pytest.raises(RobotError, match=message):
        make_robot("stretch").connect()


def test_robot_config_overrides_the_shipped_one(fake_stretch, tmp_path: Path) -> None:
    path = tmp_path / "stretch.yaml"
    path.write_text("limits:\n  max_step: 0.005\ndriver:\n  lift_range: [0.3, 0.9]\n")
    robot = make_robot("stretch", path)
    assert robot.ranges["lift"] == (0.3, 0.9)
    robot.connect()
    applied, _ = robot.send_action(np.array([0.01, 0, 0, 0, 0.001]))
    assert applied[0] == 0.005
    path.write_text("driver:\n  speed: 3\n")
    from vqbet_cli.errors import UsageError

    with pytest.raises(UsageError, match="unknown stretch options"):
        make_robot("stretch", path)


class _StretchPolicy:
    """A policy of Stretch's shapes that stalls or is interrupted at a chosen call."""

    obs_dim, action_dim, env = 7, 5, None

    def __init__(self, at: int, stall_s: float = 0.0, interrupt: bool = False) -> None:
        self.at, self.stall_s, self.interrupt = at, stall_s, interrupt
        self.calls, self.live = 0, False

    def reset(self, batch_size: int = 1, keys=None) -> None:
        self.calls, self.live = 0, keys is not None

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.live and self.calls == self.at:
            if self.interrupt:
                raise KeyboardInterrupt
            import time

            time.sleep(self.stall_s)
        self.calls += 1
        return np.array([0.005, 0.0, 0.0, 0.0, 0.5])


def _stretch_deploy(policy: _StretchPolicy, tmp_path: Path, closed: list[int]):
    from vqbet_cli.robots.loop import LoopConfig, run_deployment
    from vqbet_cli.robots.recording import DeployRecording

    class Recording(DeployRecording):
        def close(self):
            closed.append(len(FakeStretch.instances[-1].log))  # log length at closing
            return super().close()

    recording = Recording(tmp_path / "rec.zarr", env="stretch", hz=50, force=False, attrs={})
    with make_robot("stretch") as robot:
        return run_deployment(
            robot, policy, LoopConfig(hz=50.0, max_steps=40, watchdog_s=0.2), recording
        )


def test_watchdog_stops_the_stretch_during_a_stalled_policy(fake_stretch, tmp_path: Path) -> None:
    summary = _stretch_deploy(_StretchPolicy(at=4, stall_s=0.6), tmp_path, [])
    hw = FakeStretch.instances[-1]
    stops = [i for i, e in enumerate(hw.log) if e[:2] == ("base", "set_velocity")]
    translations = [i for i, e in enumerate(hw.log) if e[1] == "translate_by"]
    assert summary.watchdog_fired and len(translations) == 4
    assert stops and stops[0] > translations[-1]  # stopped after the last command, mid-stall


def test_ctrl_c_stops_the_stretch_before_the_recording_closes(fake_stretch, tmp_path) -> None:
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.data.validate import validate_store
    from vqbet_cli.robots.loop import DeployInterrupted

    closed: list[int] = []
    with pytest.raises(DeployInterrupted):
        _stretch_deploy(_StretchPolicy(at=3, interrupt=True), tmp_path, closed)
    hw = FakeStretch.instances[-1]
    first_stop = next(i for i, e in enumerate(hw.log) if e[:2] == ("base", "set_velocity"))
    assert first_stop < closed[0]  # the robot was stopped before the recording closed
    assert not any(e[1] == "translate_by" for e in hw.log[first_stop:])
    assert validate_store(tmp_path / "rec.zarr") == []
    assert EpisodeStore.open(tmp_path / "rec.zarr").n_steps == 3


class _FakeCapture:
    """OpenCV's VideoCapture over a fixed BGR test pattern: blue left half, red right."""

    released = False

    def __init__(self, device: object) -> None:
        self.device = device
        self.frame = np.zeros((480, 640, 3), dtype=np.uint8)
        self.frame[:, :320, 0] = 255  # B
        self.frame[:, 320:, 2] = 255  # R

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return self.device != "missing"

    def set(self, prop: int, value: float) -> bool:
        return True

    def read(self) -> tuple[bool, np.ndarray]:
        return True, self.frame.copy()

    def release(self) -> None:
        _FakeCapture.released = True


@pytest.fixture
def fake_cv2(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    cv2 = types.ModuleType("cv2")
    cv2.VideoCapture = _FakeCapture  # type: ignore[attr-defined]
    cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT = 3, 4  # type: ignore[attr-defined]
    cv2.COLOR_BGR2RGB = 4  # type: ignore[attr-defined]
    cv2.cvtColor = lambda frame, code: frame[..., ::-1]  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "cv2", cv2)
    monkeypatch.setattr(_FakeCapture, "released", False)
    return cv2


def _camera_config(tmp_path: Path, device: str = "0") -> Path:
    path = tmp_path / "stretch.yaml"
    path.write_text(
        f"driver:\n  camera: {{kind: opencv, name: head, size: [96, 96], device: '{device}'}}\n"
    )
    return path


def test_the_head_camera_gives_rgb_frames_of_the_policys_size(
    fake_stretch, fake_cv2, tmp_path: Path
) -> None:
    robot = make_robot("stretch", _camera_config(tmp_path))
    assert robot.spec.observation == {"state": (7,), "head": (96, 96, 3)}
    robot.connect()
    reading = robot.get_observation()
    frame = reading.values["head"]
    assert frame.shape == (96, 96, 3) and frame.dtype == np.uint8
    # BGR became RGB: red on the left (the BGR blue), blue on the right.
    assert tuple(frame[48, 10]) == (0, 0, 255) and tuple(frame[48, 85]) == (255, 0, 0)
    assert reading.state.shape == (7,)
    robot.disconnect()
    assert _FakeCapture.released


def test_a_camera_that_will_not_open_stops_the_robot_and_says_so(
    fake_stretch, fake_cv2, tmp_path: Path
) -> None:
    robot = make_robot("stretch", _camera_config(tmp_path, device="missing"))
    with pytest.raises(RobotError, match="could not open camera 'missing'"):
        robot.connect()
    assert ("robot", "stop") in FakeStretch.instances[-1].log


def test_a_camera_without_its_package_names_what_to_install(
    fake_stretch, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # as on a machine without OpenCV
    robot = make_robot("stretch", _camera_config(tmp_path))
    with pytest.raises(RobotError, match=r"needs the cv2 package.*pip install"):
        robot.connect()


def test_a_policy_over_the_head_camera_fits_and_one_without_it_is_refused(
    fake_stretch, fake_cv2, tmp_path: Path
) -> None:
    from types import SimpleNamespace

    from vqbet_cli.config import ObservationConfig
    from vqbet_cli.errors import UsageError
    from vqbet_cli.models.observed import ObservationEncoder
    from vqbet_cli.models.vision import EncoderConfig
    from vqbet_cli.robots.interface import check_policy_fits

    robot = make_robot("stretch", _camera_config(tmp_path))

    def policy(camera: str) -> SimpleNamespace:
        config = ObservationConfig(cameras=[camera], state=["state"], encoder=EncoderConfig())
        encoder = ObservationEncoder(config, 7)
        return SimpleNamespace(encoder=encoder, obs_dim=71, action_dim=5, env=None)

    check_policy_fits(robot.spec, policy("head"))
    with pytest.raises(UsageError, match="reads wrist, which the robot does not observe"):
        check_policy_fits(robot.spec, policy("wrist"))
