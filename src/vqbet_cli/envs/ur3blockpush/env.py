"""UR3 BlockPush: a UR3 arm pushes two blocks into their goal circles, either block first
(after the UR3 BlockPush task of C-BeT and VQ-BeT).

MuJoCo scene (scene.py): the arm stands at the origin of a table; two 4 cm blocks start in
front of it, block 0 on the right (y < 0) and block 1 on the left; each has its own goal
circle (radius GOAL_RADIUS, 0.05 m) on the far side, at GOALS. A block is placed the first
time its centre is within GOAL_RADIUS of its goal's; placements are sticky, and the mode is
which block was placed first (2 modes). The episode succeeds, and ends, once both are
placed, or is cut at `max_steps` (1000).

Units are metres and seconds. Action: (dx, dy), the move of the end effector's target in
one control step (CONTROL_HZ = 20), each clipped to [-MAX_ACTION, MAX_ACTION] and the target
to WORKSPACE. The target sits at the fixed height TIP_Z; each step an inverse-kinematics
solve (damped least squares on the tip's position, with the rod kept vertical) turns it
into joint angles, which the arm's position servos track over the physics substeps.

Observation (float32, OBS_DIM = 6, OBS_FIELDS): end effector x, y (the rod's tip, as it
is, not its target), block 0 x, y, block 1 x, y.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from vqbet_cli.envs.options import (
    checked_action,
    checked_render_mode,
    headless_mujoco,
    reset_state,
)
from vqbet_cli.envs.ur3blockpush import scene

headless_mujoco()  # before anything imports mujoco

OBS_FIELDS = ["effector_x", "effector_y", "block0_x", "block0_y", "block1_x", "block1_y"]
OBS_DIM = 6
ACTION_DIM = 2
N_MODES = 2
MAX_STEPS = 1000
CONTROL_HZ = 20
SUBSTEPS = round(1.0 / (CONTROL_HZ * scene.TIMESTEP))
GOAL_RADIUS = scene.GOAL_RADIUS
MAX_ACTION = 0.02
TIP_Z = 0.02  # the rod's tip at the blocks' mid-height
WORKSPACE = ((0.1, 0.5), (-0.3, 0.3))  # (x range, y range) of the effector's target
EFFECTOR_START = (0.15, 0.0)
GOALS = scene.GOALS
BLOCK_START = ((0.27, -0.08), (0.27, 0.08))  # centres of the start boxes
BLOCK_JITTER = 0.02  # each start coordinate ~ centre + U(-jitter, jitter)
START_YAW = math.pi / 8
# State layout (get_state, reset(options={"state": ...})): block 0 x y yaw, block 1 x y
# yaw, effector target x y.
STATE_DIM = 8
# A seed posture for the inverse kinematics: elbow up, wrist above the tip, rod vertical
# (the solution for the tip at (0.25, 0, TIP_Z)).
HOME_JOINTS = (2.675, -1.515, 2.463, -2.519, -1.571, -0.465)
IK_ITERATIONS = 8
IK_DAMPING = 1e-4


def mode_name(mode: int) -> str:
    """'block 0 first', 'block 1 first', or 'none' for -1."""
    if mode == -1:
        return "none"
    if mode not in (0, 1):
        raise ValueError(f"mode must be -1, 0 or 1, not {mode}")
    return f"block {mode} first"


def sample_start_state(rng: np.random.Generator) -> np.ndarray:
    """A start state (the get_state layout) from rng: each block's x, y, then yaw."""
    values = []
    for cx, cy in BLOCK_START:
        x, y = rng.uniform(-BLOCK_JITTER, BLOCK_JITTER, size=2)
        values += [cx + x, cy + y, rng.uniform(-START_YAW, START_YAW)]
    return np.array([*values, *EFFECTOR_START], dtype=np.float64)


class UR3Arm:
    """The MuJoCo model and data, with the IK that maps the tip's target to servo angles."""

    def __init__(self) -> None:
        import mujoco

        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(scene.scene_xml())
        self.data = mujoco.MjData(self.model)
        # A second data for the IK's kinematics, so solving never disturbs the simulation.
        self.ik_data = mujoco.MjData(self.model)
        joints = [self.model.joint(name) for name in scene.JOINTS]
        self.qpos_index = np.array([j.qposadr[0] for j in joints])
        self.dof_index = np.array([j.dofadr[0] for j in joints])
        self.tip = self.model.site("tip").id
        self.flange = self.model.body("flange").id
        self.blocks = [self.model.joint(f"block{i}").qposadr[0] for i in range(2)]
        self.block_bodies = [self.model.body(f"block{i}").id for i in range(2)]
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def solve(self, target: np.ndarray, joints: np.ndarray, iterations: int) -> np.ndarray:
        """Joint angles that put the tip at `target` (3,) with the rod vertical, from
        `joints` on (damped least squares; a few iterations from the last solution suffice
        for one control step's move)."""
        mujoco, model, data = self.mujoco, self.model, self.ik_data
        q = np.array(joints, dtype=np.float64)
        for _ in range(iterations):
            data.qpos[self.qpos_index] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            position_error = target - data.site_xpos[self.tip]
            rod = data.xmat[self.flange].reshape(3, 3)[:, 2]  # points from flange to tip
            error = np.concatenate([position_error, np.cross(rod, (0.0, 0.0, -1.0))])
            mujoco.mj_jacSite(model, data, self._jacp, self._jacr, self.tip)
            jac = np.vstack([self._jacp[:, self.dof_index], self._jacr[:, self.dof_index]])
            q += jac.T @ np.linalg.solve(jac @ jac.T + IK_DAMPING * np.eye(6), error)
        return q

    def set_state(self, state: np.ndarray) -> np.ndarray:
        """Blocks at rest where `state` puts them and the arm still, its tip at the state's
        effector target; returns the target (3,)."""
        mujoco, model, data = self.mujoco, self.model, self.data
        mujoco.mj_resetData(model, data)
        for i, adr in enumerate(self.blocks):
            x, y, yaw = state[3 * i : 3 * i + 3]
            data.qpos[adr : adr + 7] = [x, y, scene.BLOCK_HALF, math.cos(yaw / 2), 0, 0,
                                        math.sin(yaw / 2)]  # fmt: skip
        target = np.array([state[6], state[7], TIP_Z])
        joints = self.solve(target, np.array(HOME_JOINTS), 100)
        data.qpos[self.qpos_index] = joints
        data.ctrl[:] = joints
        mujoco.mj_forward(model, data)
        return target

    def step(self, target: np.ndarray) -> None:
        """One control step: the servos' targets from the IK, then the substeps."""
        data = self.data
        data.ctrl[:] = self.solve(target, data.ctrl, IK_ITERATIONS)
        self.mujoco.mj_step(self.model, data, nstep=SUBSTEPS)

    @property
    def tip_xy(self) -> np.ndarray:
        return self.data.site_xpos[self.tip][:2].copy()

    def block_pose(self, i: int) -> tuple[float, float, float]:
        """Block i's x, y and yaw (about the vertical)."""
        adr = self.blocks[i]
        x, y = self.data.qpos[adr : adr + 2]
        w, qx, qy, qz = self.data.qpos[adr + 3 : adr + 7]
        yaw = math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        return float(x), float(y), yaw


class UR3BlockPushEnv(gym.Env):
    """Gymnasium UR3 BlockPush with the 6-number observation (see the module docstring).

    reset(seed=S) draws the blocks from np.random.default_rng(S); reset(options={"state":
    s}) starts from an 8-number `get_state` vector instead; options={"first": b} commands
    block b first (goals.py), scored in info["commanded_placed"].
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self, render_mode: str | None = None, render_size: int = 96, max_steps: int = MAX_STEPS
    ) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, not {max_steps}")
        self.render_mode = checked_render_mode(render_mode)
        self.render_size = int(render_size)
        self.max_steps = int(max_steps)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(OBS_DIM,), dtype=np.float32)
        self.action_space = gym.spaces.Box(
            -MAX_ACTION, MAX_ACTION, shape=(ACTION_DIM,), dtype=np.float32
        )
        self.arm = UR3Arm()
        self.target = np.array([*EFFECTOR_START, TIP_Z])
        self.placed: list[int] = []
        self._steps = 0
        self._first: int | None = None  # the commanded first block (goals.py)
        self._renderer: Any = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        from vqbet_cli.envs.ur3blockpush.goals import first_block

        self._first = first_block(options) if options and "first" in options else None
        state = reset_state(options, STATE_DIM, seed, self.np_random, sample_start_state)
        self.target = self.arm.set_state(state)
        self.placed = []
        self._steps = 0
        self._update_placements()
        return self._observation(), self._info()

    def step(
        self, action: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        what = f"a UR3 BlockPush action is {ACTION_DIM} finite numbers (dx, dy in metres)"
        a = checked_action(action, ACTION_DIM, what)
        step = np.clip(a, -MAX_ACTION, MAX_ACTION)
        for axis, (low, high) in enumerate(WORKSPACE):
            self.target[axis] = min(max(self.target[axis] + step[axis], low), high)
        self.arm.step(self.target)
        self._steps += 1
        self._update_placements()
        n_placed = len(self.placed)
        terminated = n_placed == 2
        truncated = self._steps >= self.max_steps and not terminated
        return self._observation(), n_placed / 2.0, terminated, truncated, self._info()

    def in_goal(self) -> list[bool]:
        """Whether each block's centre is within GOAL_RADIUS of its goal's now."""
        rows = []
        for i, (gx, gy) in enumerate(GOALS):
            x, y, _ = self.arm.block_pose(i)
            rows.append(math.hypot(x - gx, y - gy) <= GOAL_RADIUS)
        return rows

    def _update_placements(self) -> None:
        for i, inside in enumerate(self.in_goal()):
            if inside and i not in self.placed:
                self.placed.append(i)

    def _observation(self) -> np.ndarray:
        b0, b1 = self.arm.block_pose(0), self.arm.block_pose(1)
        return np.array([*self.arm.tip_xy, b0[0], b0[1], b1[0], b1[1]], dtype=np.float32)

    def _info(self) -> dict[str, Any]:
        n_placed = len(self.placed)
        info = {
            "placed": list(self.placed),
            "n_placed": n_placed,
            "mode": self.placed[0] if self.placed else -1,
            "is_success": n_placed == 2,
            "blocks_in_goal_now": sum(self.in_goal()),
        }
        if self._first is not None:
            from vqbet_cli.envs.ur3blockpush.goals import commanded_placed

            info["commanded_placed"] = commanded_placed(self._first, self.placed)
            info["commanded_success"] = info["commanded_placed"] == 2
        return info

    def get_state(self) -> np.ndarray:
        """The scene as STATE_DIM float64 numbers (block poses, effector target);
        `reset(options={"state": ...})` restores it (blocks at rest, placements cleared)."""
        b0, b1 = self.arm.block_pose(0), self.arm.block_pose(1)
        return np.array([*b0, *b1, *self.target[:2]], dtype=np.float64)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = self.arm.mujoco.Renderer(
                self.arm.model, self.render_size, self.render_size
            )
        self._renderer.update_scene(self.arm.data, camera=_overhead_camera(self.arm.mujoco))
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _overhead_camera(mujoco: Any) -> Any:
    """A free camera looking down on the table over the arm's shoulder."""
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (0.33, 0.0, 0.0)
    camera.distance, camera.azimuth, camera.elevation = 0.8, 0.0, -80.0
    return camera
