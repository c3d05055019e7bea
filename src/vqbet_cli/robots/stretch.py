"""`stretch`: Hello Robot Stretch through `stretch_body` (the optional `[stretch]` extra).

The policy's action is 5 numbers, as in prior VQ-BeT deployments on Stretch: the relative
end-effector translation (dx, dy, dz, metres, in the base frame: x forward, z up), the
relative wrist yaw (radians), and the gripper opening (0 closed .. 1 open). They map to:
dx -> base translate_by, dy -> arm extension (the arm reaches out along the base's -y, so
`arm_sign` is -1 by default), dz -> lift, yaw -> wrist_yaw, gripper -> stretch_gripper.
Joint targets are clamped to the configured ranges from the current joint state, and the
base's travel from where the episode began is bounded, before anything is sent.

The observation `state` is 7 numbers: base x, y, theta (odometry), lift, arm, wrist yaw and
gripper position. With the `camera` option, each reading also holds the head camera's RGB
frame under `camera.name` (default `head`), at the size the policy reads (`camera.size`),
from a RealSense (pyrealsense2, the head's D435i) or any camera OpenCV opens: a policy over
named parts then sees `head` beside `state`, and `deploy --record` stores the frames.
`stretch_body` is imported only on this path: on a machine that is not a configured Stretch
its import fails in several ways (see `import_stretch_body`).
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from vqbet_cli.errors import RobotError, UsageError
from vqbet_cli.robots.cameras import CameraConfig, open_camera
from vqbet_cli.robots.interface import STATE_KEY, Observation, Robot, RobotSpec, now
from vqbet_cli.robots.safety import RobotConfig, SafetyLimiter

ACTION_NAMES = ("dx", "dy", "dz", "dyaw", "gripper")
STATE_NAMES = ("base_x", "base_y", "base_theta", "lift", "arm", "wrist_yaw", "gripper")
INSTALL_HINT = "pip install 'vqbet-cli[stretch]'"

# Driver options and their defaults (metres, radians, stretch_gripper units, m/s, rad/s).
DEFAULT_OPTIONS: dict[str, Any] = {
    "lift_range": [0.2, 1.05],
    "arm_range": [0.0, 0.5],
    "wrist_yaw_range": [-1.3, 3.0],
    "base_travel": 0.5,  # the furthest the base may drive from where the episode began
    "gripper_closed": -50.0,
    "gripper_open": 50.0,
    "arm_sign": -1.0,
    "base_speed": 0.05,
    "lift_speed": 0.05,
    "arm_speed": 0.05,
    "wrist_speed": 0.5,
    # The head camera: null (none), or {kind: realsense | opencv, name, size, device, fps}.
    "camera": None,
}


def import_stretch_body() -> Any:
    """`stretch_body.robot`, or a RobotError that names what this machine is missing."""
    try:
        return importlib.import_module("stretch_body.robot")
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.split(".")[0] == "stretch_body":
            raise RobotError(
                f"Hello Robot Stretch support needs the stretch_body package, which is not "
                f"installed: {INSTALL_HINT} (on the robot's own computer)"
            ) from None
        raise RobotError(
            f"stretch_body is installed but its dependency '{exc.name}' is missing: "
            f"reinstall with {INSTALL_HINT}"
        ) from None
    except KeyError as exc:
        raise RobotError(
            f"stretch_body found no fleet configuration ({exc} is not set): this machine is "
            "not set up as a Stretch robot (see docs/deploy.md)"
        ) from None
    except SystemExit:
        raise RobotError(
            "stretch_body could not load the robot's fleet configuration files under "
            "$HELLO_FLEET_PATH/$HELLO_FLEET_ID: this machine is not a configured Stretch"
        ) from None
    except (ImportError, OSError) as exc:
        # e.g. pyrealsense2 without libusb on a machine with no robot attached
        raise RobotError(f"stretch_body failed to load ({exc}): is this a Stretch robot?") from None


class StretchRobot(Robot):
    def __init__(self, config: RobotConfig) -> None:
        options = dict(DEFAULT_OPTIONS)
        unknown = set(config.driver) - set(DEFAULT_OPTIONS)
        if unknown:
            raise UsageError(
                f"unknown stretch options {sorted(unknown)} "
                f"(known: {', '.join(sorted(DEFAULT_OPTIONS))})"
            )
        options.update(config.driver)
        self.options = options
        self.ranges = {
            joint: _range(options[f"{joint}_range"], joint)
            for joint in ("lift", "arm", "wrist_yaw")
        }
        observation: dict[str, tuple[int, ...]] = {STATE_KEY: (len(STATE_NAMES),)}
        cameras: dict[str, tuple[int, int, int]] = {}
        self.camera_config: CameraConfig | None = None
        self.camera_name = "head"
        if options["camera"] is not None:
            camera = dict(options["camera"])
            self.camera_name = str(camera.pop("name", "head"))
            if self.camera_name == STATE_KEY:
                raise UsageError(f"the camera cannot be named '{STATE_KEY}'")
            self.camera_config = CameraConfig.from_options(camera)
            cameras[self.camera_name] = (*self.camera_config.size, 3)
            observation.update(cameras)
        self._spec = RobotSpec(
            name="stretch",
            observation=observation,
            action_dim=len(ACTION_NAMES),
            action_names=ACTION_NAMES,
            cameras=cameras,
        )
        self._camera: Any = None
        super().__init__(SafetyLimiter(config.limits, len(ACTION_NAMES), ACTION_NAMES))
        self._robot: Any = None
        self._base_start: np.ndarray | None = None

    @property
    def spec(self) -> RobotSpec:
        return self._spec

    # ----- connection ---------------------------------------------------------------
    def _connect(self) -> None:
        module = import_stretch_body()
        robot = module.Robot()
        if not robot.startup():
            _quietly_stop(robot)
            raise RobotError(
                "Stretch hardware did not start (stretch_body's startup() failed): is the "
                "robot powered on, with its USB devices present and no other process using them?"
            )
        homed = getattr(robot, "is_homed", None) or getattr(robot, "is_calibrated", None)
        if homed is not None and not homed():
            _quietly_stop(robot)
            raise RobotError("Stretch is not homed: run `stretch_robot_home.py` first")
        if self.camera_config is not None:
            try:
                self._camera = open_camera(self.camera_config)
            except BaseException:
                _quietly_stop(robot)
                raise
        self._robot = robot

    def _disconnect(self) -> None:
        robot, self._robot = self._robot, None
        camera, self._camera = self._camera, None
        if camera is not None:
            with contextlib.suppress(Exception):
                camera.close()
        if robot is not None:
            robot.stop()  # stretch_body's shutdown: stops motion, closes the devices

    def runstopped(self) -> bool:
        if self._robot is None:
            return True
        return bool(self._robot.pimu.status.get("runstop_event", True))

    # ----- readings -------------------------------------------------------------------
    def joints(self) -> dict[str, float]:
        r = self._robot
        gripper = r.end_of_arm.status["stretch_gripper"]
        return {
            "base_x": float(r.base.status["x"]),
            "base_y": float(r.base.status["y"]),
            "base_theta": float(r.base.status["theta"]),
            "lift": float(r.lift.status["pos"]),
            "arm": float(r.arm.status["pos"]),
            "wrist_yaw": float(r.end_of_arm.status["wrist_yaw"]["pos"]),
            # The gripper is commanded in stretch_body's percent units; read the same.
            "gripper": float(gripper.get("pos_pct", gripper.get("pos", 0.0))),
        }

    def _read(self) -> Observation:
        joints = self.joints()
        state = np.array([joints[name] for name in STATE_NAMES], dtype=np.float32)
        values = {STATE_KEY: state}
        if self._camera is not None:
            values[self.camera_name] = self._camera.read()
        return Observation(values, now())

    def begin_episode(self, seed: int, goal: Mapping[str, Any] | None = None) -> None:
        super().begin_episode(seed, goal)
        joints = self.joints()
        self._base_start = np.array([joints["base_x"], joints["base_y"]])

    # ----- commands ---------------------------------------------------------------------
    def _driver_limits(self, action: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Clamp joint targets to their ranges and the base to its travel, from the state now."""
        joints = self.joints()
        out = action.copy()
        hits: list[str] = []
        sign = float(self.options["arm_sign"])
        for index, joint, scale in ((1, "arm", sign), (2, "lift", 1.0), (3, "wrist_yaw", 1.0)):
            low, high = self.ranges[joint]
            target = joints[joint] + scale * out[index]
            clamped = min(max(target, low), high)
            if clamped != target:
                hits.append(f"joint:{joint}")
                out[index] = (clamped - joints[joint]) / scale
        if self._base_start is not None:
            heading = np.array([np.cos(joints["base_theta"]), np.sin(joints["base_theta"])])
            here = np.array([joints["base_x"], joints["base_y"]])
            travel = float(self.options["base_travel"])
            ahead = float(np.linalg.norm(here + heading * out[0] - self._base_start))
            # Only moves that would leave the circle are cut; moving back in is always allowed.
            if ahead > travel and ahead > float(np.linalg.norm(here - self._base_start)):
                hits.append("workspace:base")
                out[0] = _allowed_travel(here - self._base_start, heading, out[0], travel)
        return out, hits

    def _send(self, action: np.ndarray) -> None:
        r, o = self._robot, self.options
        joints = self.joints()
        dx, dy, dz, dyaw, grip = (float(v) for v in action)
        r.lift.move_to(joints["lift"] + dz, v_m=o["lift_speed"])
        r.arm.move_to(joints["arm"] + o["arm_sign"] * dy, v_m=o["arm_speed"])
        r.end_of_arm.move_to("wrist_yaw", joints["wrist_yaw"] + dyaw, v_r=o["wrist_speed"])
        opening = o["gripper_closed"] + grip * (o["gripper_open"] - o["gripper_closed"])
        r.end_of_arm.move_to("stretch_gripper", opening)
        if dx:
            r.base.translate_by(dx, v_m=o["base_speed"])
        r.push_command()

    def _stop(self) -> None:
        r = self._robot
        if r is None:
            return
        joints = self.joints()
        # Hold every joint where it is and stop the base.
        r.base.set_velocity(0.0, 0.0)
        r.lift.move_to(joints["lift"])
        r.arm.move_to(joints["arm"])
        r.end_of_arm.move_to("wrist_yaw", joints["wrist_yaw"])
        r.push_command()


def _range(value: Any, joint: str) -> tuple[float, float]:
    low, high = (float(v) for v in value)
    if not low < high:
        raise UsageError(f"stretch option {joint}_range needs low < high, got {value}")
    return low, high


def _allowed_travel(offset: np.ndarray, heading: np.ndarray, step: float, travel: float) -> float:
    """The signed step along `heading` that ends on the travel circle (0 if already outside)."""
    # |offset + t * heading| = travel, solved for t with the sign of the requested step.
    b = float(offset @ heading)
    c = float(offset @ offset) - travel * travel
    disc = b * b - c
    if c > 0 or disc < 0:
        return 0.0
    root = -b + np.sqrt(disc) if step > 0 else -b - np.sqrt(disc)
    return float(np.clip(root, min(0.0, step), max(0.0, step)))


def _quietly_stop(robot: Any) -> None:
    # The devices may never have opened; there is then nothing to release.
    with contextlib.suppress(Exception):
        robot.stop()
