"""Multimodal Ant: Gymnasium's MuJoCo Ant walks to the four corners of a square, in any
order (after the Multimodal Ant task of C-BeT and VQ-BeT).

The robot is Gymnasium's Ant (its `ant.xml`: a torso on four two-joint legs, motors of
gear 150, 0.01 s physics steps, 5 per control step, so CONTROL_HZ = 20), on a plane with
four goals at GOALS, the corners (0, 0), (16, 0), (0, 16) and (16, 16). The Ant starts at
rest near its standing pose (joint noise U(-0.1, 0.1), velocity noise N(0, 0.1)) with its
torso uniform in START_BOX^2. A goal is reached the first time the torso's (x, y) comes
within GOAL_RADIUS (1.5) of it; reached goals stay reached, and the order they were
reached in is the behaviour's mode (24 orders). The episode succeeds, and ends, once all
four are reached, or is cut at `max_steps` (1200, one minute). Falling over does not end
it (the original task does not either); info["upright"] says whether the torso points up.

Action: the 8 motor commands in [-1, 1], in the model's actuator order (ACTUATED_JOINTS).
Observation (float32, OBS_DIM = 37): qpos (15: torso x y z, its quaternion w x y z, then
the eight joint angles hip_1, ankle_1, ... ankle_4), qvel (14), then the four goals' (x, y),
as the original task gives its policies.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from vqbet_cli.envs.options import (
    checked_action,
    checked_render_mode,
    headless_mujoco,
    reset_state,
)

headless_mujoco()  # before anything imports mujoco

GOALS: tuple[tuple[float, float], ...] = ((0.0, 0.0), (16.0, 0.0), (0.0, 16.0), (16.0, 16.0))
N_GOALS = len(GOALS)
GOAL_RADIUS = 1.5
START_BOX = (7.0, 9.0)
MAX_STEPS = 1200
FRAME_SKIP = 5
NQ, NV, ACTION_DIM = 15, 14, 8
OBS_DIM = NQ + NV + 2 * N_GOALS
# State layout (get_state, reset(options={"state": ...})): qpos, qvel, then which goals
# are reached in which order: slot k holds the goal reached k-th, or -1.
STATE_DIM = NQ + NV + N_GOALS
ORDERS: tuple[tuple[int, ...], ...] = tuple(itertools.permutations(range(N_GOALS)))
_ORDER_INDEX = {order: i for i, order in enumerate(ORDERS)}
_GOAL_XY = np.ravel(GOALS)  # the observation's last 8 numbers
JOINT_NOISE = 0.1
VELOCITY_NOISE = 0.1
UPRIGHT_COS = 0.0  # the torso's z axis above the horizon
JOINTS = ("hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3", "hip_4", "ankle_4")
# The motors' order in ant.xml (and so the action's): each names its joint.
ACTUATED_JOINTS = ("hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3")


def mode_name(mode: int) -> str:
    """The order of mode `mode` as goal numbers, e.g. '2 > 0 > 1 > 3'; 'none' for -1."""
    if mode == -1:
        return "none"
    if not 0 <= mode < len(ORDERS):
        raise ValueError(f"mode must be -1 or in [0, {len(ORDERS)}), not {mode}")
    return " > ".join(str(goal) for goal in ORDERS[mode])


def order_mode(order: Sequence[int]) -> int:
    """The mode of a complete order of the four goals, -1 for an incomplete one."""
    return _ORDER_INDEX.get(tuple(int(g) for g in order), -1)


@functools.cache
def ant_xml() -> str:
    """Gymnasium's Ant model, with the goals drawn as discs (no collisions) on the floor."""
    path = Path(gym.__file__).parent / "envs" / "mujoco" / "assets" / "ant.xml"
    discs = "".join(
        f'<geom name="goal{i}" type="cylinder" pos="{x} {y} 0.005" size="{GOAL_RADIUS} 0.005"'
        f' contype="0" conaffinity="0" rgba="0.9 0.3 0.3 0.35"/>'
        for i, (x, y) in enumerate(GOALS)
    )
    return path.read_text().replace("</worldbody>", discs + "</worldbody>", 1)


class AntArenaEnv(gym.Env):
    """Gymnasium Multimodal Ant with the 37-number observation (see the module docstring).

    reset(seed=S) draws the start from np.random.default_rng(S); reset(options={"state":
    s}) starts from a STATE_DIM-number `get_state` vector instead; options={"goals": [a,
    b]} commands corners a then b (goals.py), scored in info["commanded_reached"].
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self, render_mode: str | None = None, render_size: int = 96, max_steps: int = MAX_STEPS
    ) -> None:
        import mujoco

        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, not {max_steps}")
        self.render_mode = checked_render_mode(render_mode)
        self.render_size = int(render_size)
        self.max_steps = int(max_steps)
        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(ant_xml())
        self.data = mujoco.MjData(self.model)
        if (self.model.nq, self.model.nv, self.model.nu) != (NQ, NV, ACTION_DIM):
            raise RuntimeError("gymnasium's ant.xml no longer has the Ant's 15/14/8 sizes")
        motors = tuple(self.model.joint(j).name for j in self.model.actuator_trnid[:, 0])
        if motors != ACTUATED_JOINTS:
            raise RuntimeError(f"gymnasium's ant.xml drives {motors}, not {ACTUATED_JOINTS}")
        # Gymnasium's Ant starts from the model's own qpos0 (torso at 0.75 m, joints at 0).
        self.init_qpos = self.model.qpos0.copy()
        high = np.full(OBS_DIM, np.inf, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        self.reached: list[int] = []
        self._steps = 0
        self._commanded: list[int] | None = None  # the commanded corners (goals.py)
        self._renderer: Any = None

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep) * FRAME_SKIP

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        from vqbet_cli.envs.ant.goals import commanded_goals

        self._commanded = commanded_goals(options) if options and "goals" in options else None
        sample = functools.partial(sample_start_state, init_qpos=self.init_qpos)
        self._set_state(reset_state(options, STATE_DIM, seed, self.np_random, sample))
        self._steps = 0
        self._update_reached()
        return self._observation(), self._info()

    def step(
        self, action: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        what = f"an Ant action is {ACTION_DIM} finite motor commands in [-1, 1]"
        a = checked_action(action, ACTION_DIM, what)
        before = len(self.reached)
        self.data.ctrl[:] = np.clip(a, -1.0, 1.0)
        self.mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        self._steps += 1
        self._update_reached()
        terminated = len(self.reached) == N_GOALS
        truncated = self._steps >= self.max_steps and not terminated
        reward = float(len(self.reached) - before)
        return self._observation(), reward, terminated, truncated, self._info()

    def _set_state(self, state: np.ndarray) -> None:
        mujoco, model, data = self.mujoco, self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[:] = state[:NQ]
        data.qvel[:] = state[NQ : NQ + NV]
        slots = [int(g) for g in state[NQ + NV :]]
        reached = [g for g in slots if g >= 0]
        if any(g >= N_GOALS for g in slots) or len(set(reached)) != len(reached):
            raise ValueError("a state's reached goals must be distinct goal numbers or -1")
        if slots[len(reached) :] != [-1] * (N_GOALS - len(reached)):
            raise ValueError("a state's reached goals come first, the -1 slots after them")
        self.reached = reached
        mujoco.mj_forward(model, data)

    def _update_reached(self) -> None:
        x, y = self.data.qpos[:2]
        for goal, (gx, gy) in enumerate(GOALS):
            if goal not in self.reached and math.hypot(x - gx, y - gy) <= GOAL_RADIUS:
                self.reached.append(goal)

    def _observation(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel, _GOAL_XY]).astype(np.float32)

    def upright(self) -> bool:
        """Whether the torso's z axis points above the horizon."""
        _, x, y, _ = self.data.qpos[3:7]
        return bool(1.0 - 2.0 * (x * x + y * y) > UPRIGHT_COS)

    def _info(self) -> dict[str, Any]:
        n = len(self.reached)
        info = {
            "reached": list(self.reached),
            "n_reached": n,
            "mode": order_mode(self.reached) if n == N_GOALS else -1,
            "is_success": n == N_GOALS,
            "upright": self.upright(),
        }
        if self._commanded is not None:
            from vqbet_cli.envs.ant.goals import commanded_reached

            info["commanded_reached"] = commanded_reached(self._commanded, self.reached)
            info["commanded_success"] = info["commanded_reached"] == len(self._commanded)
        return info

    def get_state(self) -> np.ndarray:
        """The simulation as STATE_DIM float64 numbers; `reset(options={"state": ...})`
        restores it, goals reached included."""
        slots = [*self.reached, *[-1] * (N_GOALS - len(self.reached))]
        return np.concatenate([self.data.qpos, self.data.qvel, slots]).astype(np.float64)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = self.mujoco.Renderer(self.model, self.render_size, self.render_size)
        camera = self.mujoco.MjvCamera()
        camera.lookat[:] = (8.0, 8.0, 0.0)
        camera.distance, camera.azimuth, camera.elevation = 30.0, 90.0, -90.0
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def sample_start_state(rng: np.random.Generator, init_qpos: np.ndarray) -> np.ndarray:
    """A start state (the get_state layout): the standing pose with joint noise, small
    velocities, the torso somewhere in START_BOX^2, no goal reached."""
    qpos = init_qpos + rng.uniform(-JOINT_NOISE, JOINT_NOISE, size=NQ)
    qpos[:2] = rng.uniform(*START_BOX, size=2)
    qpos[3:7] /= np.linalg.norm(qpos[3:7])  # the noise leaves the quaternion unnormalised
    qvel = rng.normal(0.0, VELOCITY_NOISE, size=NV)
    return np.concatenate([qpos, qvel, [-1.0] * N_GOALS])
