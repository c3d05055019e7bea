"""PushT: push a T-shaped block onto a fixed goal pose with a round, position-controlled agent.

The physics reproduce the environment the Diffusion Policy human demonstrations were
recorded in (pymunk, 100 Hz physics under a 10 Hz controller), closely enough that the
recorded actions replayed from a recorded first state retrace the recorded block poses.
Details that matter for that, and that are easy to get wrong, are commented where they are.

Two observation modes: "keypoints" (the default), the 20-number keypoint vector, and
"image", Diffusion Policy's image task: the rendered top-down frame plus the agent position.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import pymunk
from shapely.geometry import Polygon
from shapely.ops import unary_union

from vqbet_cli.envs.options import checked_render_mode, start_state, vector_option
from vqbet_cli.envs.pusht.geometry import (
    AGENT_RADIUS,
    GOAL_POSE,
    T_BAR,
    T_KEYPOINTS,
    T_STEM,
    WALL_RADIUS,
    WALL_SEGMENTS,
    WORLD_SIZE,
    rotation,
    t_parts_world,
)

SIM_HZ = 100
CONTROL_HZ = 10
K_P, K_V = 100.0, 20.0
MAX_STEPS = 300
SUCCESS_COVERAGE = 0.95
OBS_DIM = 2 * len(T_KEYPOINTS) + 2
OBS_MODES = ("keypoints", "image", "two-camera")
# The two-camera mode's second view: the scene at this zoom, centred on the agent (a camera
# riding on it, as a wrist camera rides on a gripper).
WRIST_ZOOM = 2
IMAGE_SIZE = 96  # the recorded demos' frame size


def block_keypoints(block_pose: Sequence[float]) -> np.ndarray:
    """The 9 keypoints (9, 2) in world pixels for a block pose (x, y, angle)."""
    x, y, angle = (float(v) for v in block_pose)
    return T_KEYPOINTS @ rotation(angle).T + np.array([x, y])


def keypoints_from_states(states: np.ndarray) -> np.ndarray:
    """Vectorised `block_keypoints` for recorded states (N, 5) -> (N, 9, 2)."""
    states = np.asarray(states, dtype=np.float64)
    c, s = np.cos(states[:, 4]), np.sin(states[:, 4])
    kx, ky = T_KEYPOINTS[:, 0], T_KEYPOINTS[:, 1]
    wx = states[:, 2:3] + c[:, None] * kx - s[:, None] * ky
    wy = states[:, 3:4] + s[:, None] * kx + c[:, None] * ky
    return np.stack([wx, wy], axis=-1)


def observation_vector(keypoints: np.ndarray, agent_pos: Sequence[float]) -> np.ndarray:
    """The 20-number observation: keypoints flattened x0, y0, x1, y1, ... then agent x, y."""
    return np.concatenate([np.asarray(keypoints).reshape(-1), np.asarray(agent_pos)]).astype(
        np.float32
    )


def t_polygon(pose: Sequence[float]) -> Polygon:
    """The T's outline in world pixels at a pose (x, y, angle) of its body origin."""
    return unary_union([Polygon(part) for part in t_parts_world(pose)])


_GOAL_POLYGON = t_polygon(GOAL_POSE)


def coverage(block_pose: Sequence[float], goal_pose: Sequence[float] | None = None) -> float:
    """Share of the goal T's area that the block covers (the task's goal pose, or a
    commanded one)."""
    goal = _GOAL_POLYGON if goal_pose is None else t_polygon(goal_pose)
    return float(goal.intersection(t_polygon(block_pose)).area / goal.area)


class PushTSim:
    """The bare physics: agent, T block and walls in a pymunk space."""

    def __init__(self) -> None:
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 0.0
        walls = [
            pymunk.Segment(self.space.static_body, a, b, WALL_RADIUS) for a, b in WALL_SEGMENTS
        ]
        self.space.add(*walls)
        self.agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.agent.position = (256.0, 400.0)
        self.space.add(self.agent, pymunk.Circle(self.agent, AGENT_RADIUS))
        # The recording's inertia is twice the bar's moment: both moments were computed from
        # the bar's vertices. Friction stays at pymunk's default (0): the recording set it on
        # the bodies, where pymunk ignores it.
        bar_moment = pymunk.moment_for_poly(1.0, T_BAR)
        self.block = pymunk.Body(1.0, 2.0 * bar_moment)
        bar, stem = pymunk.Poly(self.block, T_BAR), pymunk.Poly(self.block, T_STEM)
        cog_x = (bar.center_of_gravity.x + stem.center_of_gravity.x) / 2
        cog_y = (bar.center_of_gravity.y + stem.center_of_gravity.y) / 2
        self.block.center_of_gravity = (cog_x, cog_y)
        self.block.position = (256.0, 300.0)
        self.space.add(self.block, bar, stem)
        self.n_contacts = 0
        self.space.on_collision(post_solve=self._count_contacts)

    def _count_contacts(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        self.n_contacts += len(arbiter.contact_point_set.points)

    def set_state(self, state: Sequence[float]) -> None:
        """Place agent and block at (agent x, y, block x, y, block angle), then settle 0.01 s."""
        ax, ay, bx, by, angle = (float(v) for v in state)
        self.agent.position = (ax, ay)
        self.agent.velocity = (0.0, 0.0)
        # pymunk rotates about the centre of gravity: set the angle first so that the
        # position set afterwards is the body origin's, as recorded.
        self.block.angle = angle
        self.block.position = (bx, by)
        self.block.velocity = (0.0, 0.0)
        self.block.angular_velocity = 0.0
        self.space.step(1.0 / SIM_HZ)

    def step(self, target: Sequence[float]) -> None:
        """One control step: 10 physics steps of a PD controller pulling the agent to `target`."""
        dt = 1.0 / SIM_HZ
        tx, ty = float(target[0]), float(target[1])
        self.n_contacts = 0
        for _ in range(SIM_HZ // CONTROL_HZ):
            pos, vel = self.agent.position, self.agent.velocity
            ax = K_P * (tx - pos.x) + K_V * (0.0 - vel.x)
            ay = K_P * (ty - pos.y) + K_V * (0.0 - vel.y)
            self.agent.velocity = (vel.x + ax * dt, vel.y + ay * dt)
            self.space.step(dt)

    @property
    def agent_pos(self) -> np.ndarray:
        return np.array(self.agent.position, dtype=np.float64)

    @property
    def block_pose(self) -> np.ndarray:
        pos = self.block.position
        return np.array([pos.x, pos.y, self.block.angle % (2 * math.pi)], dtype=np.float64)

    @property
    def state(self) -> np.ndarray:
        """(agent x, y, block x, y, block angle mod 2 pi), the recorded state's layout."""
        return np.concatenate([self.agent_pos, self.block_pose])


def legacy_seed_state(seed: int) -> np.ndarray:
    """The start state drawn from a seed, in the original's legacy RandomState order."""
    rs = np.random.RandomState(seed=seed)
    return np.array(
        [
            rs.randint(50, 450),
            rs.randint(50, 450),
            rs.randint(100, 400),
            rs.randint(100, 400),
            rs.randn() * 2 * np.pi - np.pi,
        ],
        dtype=np.float64,
    )


def checked_obs_mode(obs_mode: str) -> str:
    """One of OBS_MODES, or a ValueError naming them."""
    if not isinstance(obs_mode, str) or obs_mode not in OBS_MODES:
        raise ValueError(f"obs_mode must be one of {', '.join(OBS_MODES)}, not {obs_mode!r}")
    return obs_mode


def checked_image_size(image_size: int) -> int:
    """A positive whole number of pixels (the side of the square frame), or a ValueError."""
    if (
        isinstance(image_size, bool)
        or not isinstance(image_size, int | np.integer)
        or image_size < 1
    ):
        raise ValueError(f"image_size must be a positive integer, not {image_size!r}")
    return int(image_size)


Observation = np.ndarray | dict[str, np.ndarray]


class PushTEnv(gym.Env):
    """Gymnasium PushT with the 20-number keypoint observation, or an image observation.

    reset(seed=S) draws the start state like the original; reset(options={"state": s})
    starts from a given 5-number state (agent x, y, block x, y, block angle), and
    options={"goal_pose": (x, y, angle)} commands another goal for the episode (coverage
    and success are then against it; a goal-conditioned policy's commanded goal).

    obs_mode="image" observes {"img": (image_size, image_size, 3) uint8 RGB frame,
    "agent_pos": (2,) float32 agent x, y in world pixels}, the keys and layout of the
    recorded demos (data/img, and data/state's first two columns). At image_size=96 the
    frame is the one the demos hold at the same state. Diffusion Policy's PushTImageEnv
    observes the same frame and agent position, as "image" scaled to 0..1 channels-first.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        render_mode: str | None = None,
        render_size: int = 96,
        max_steps: int = MAX_STEPS,
        obs_mode: str = "keypoints",
        image_size: int = IMAGE_SIZE,
    ) -> None:
        self.render_mode = checked_render_mode(render_mode)
        self.obs_mode = checked_obs_mode(obs_mode)
        self.image_size = checked_image_size(image_size)
        self.render_size = int(render_size)
        self.max_steps = int(max_steps)
        if self.obs_mode != "keypoints":
            side = self.image_size
            frame = gym.spaces.Box(0, 255, shape=(side, side, 3), dtype=np.uint8)
            cameras = {"img": frame}
            if self.obs_mode == "two-camera":
                cameras["wrist"] = frame
            # Targets inside the action space keep the agent inside 0..512 (it follows its
            # target without overshoot); the demos' agent stays within 13..511.
            self.observation_space = gym.spaces.Dict(
                {
                    **cameras,
                    "agent_pos": gym.spaces.Box(
                        0.0, float(WORLD_SIZE), shape=(2,), dtype=np.float32
                    ),
                }
            )
        else:
            # Keypoints leave the walled area by a few pixels when the block is pressed into
            # a wall (the demos reach 521 px); the margin keeps every reachable state inside.
            margin = 64.0
            self.observation_space = gym.spaces.Box(
                -margin, WORLD_SIZE + margin, shape=(OBS_DIM,), dtype=np.float32
            )
        self.action_space = gym.spaces.Box(0.0, float(WORLD_SIZE), shape=(2,), dtype=np.float32)
        self.sim = PushTSim()
        self._steps = 0
        self._start_angle = 0.0
        self.goal_pose: tuple[float, ...] | None = None  # None: the task's GOAL_POSE

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        state = start_state(options, 5)
        goal = vector_option(options, "goal_pose", 3)
        self.goal_pose = None if goal is None else tuple(float(v) for v in goal)
        if state is None:
            start_seed = seed if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
            state = legacy_seed_state(start_seed)
        self.sim = PushTSim()
        self.sim.set_state(state)
        self._steps = 0
        self._start_angle = float(self.sim.block.angle)
        return self._observation(), self._info()

    def step(
        self, action: Sequence[float]
    ) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (2,) or not np.all(np.isfinite(action)):
            raise ValueError("a PushT action is 2 finite numbers (target x, y in pixels)")
        self.sim.step(action)
        self._steps += 1
        info = self._info()
        reward = float(np.clip(info["coverage"] / SUCCESS_COVERAGE, 0.0, 1.0))
        terminated = bool(info["is_success"])
        truncated = self._steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, info

    def _observation(self) -> Observation:
        agent_pos = self.sim.agent_pos
        if self.obs_mode == "keypoints":
            return observation_vector(block_keypoints(self.sim.block_pose), agent_pos)
        # Cast the same float64 position as the keypoint vector does, so the two agree.
        obs = {"img": self._draw(self.image_size), "agent_pos": agent_pos.astype(np.float32)}
        if self.obs_mode == "two-camera":
            obs["wrist"] = self._wrist_view()
        return {name: obs[name] for name in self.observation_space.spaces}

    def _wrist_view(self) -> np.ndarray:
        """The scene at WRIST_ZOOM times the scale, cut to `image_size` around the agent
        (white beyond the world's edge)."""
        side = self.image_size
        big = self._draw(side * WRIST_ZOOM)
        padded = np.pad(big, ((side, side), (side, side), (0, 0)), constant_values=255)
        centre = np.round(self.sim.agent_pos * side * WRIST_ZOOM / WORLD_SIZE).astype(int) + side
        top, left = centre[1] - side // 2, centre[0] - side // 2
        return padded[top : top + side, left : left + side].copy()

    def _draw(self, size: int) -> np.ndarray:
        from vqbet_cli.envs.pusht.render import render_pusht

        goal = {} if self.goal_pose is None else {"goal_pose": self.goal_pose}
        return render_pusht(self.sim.agent_pos, self.sim.block_pose, size=size, **goal)

    def _info(self) -> dict[str, Any]:
        pose = self.sim.block_pose
        cov = coverage(pose, self.goal_pose)
        return {
            "coverage": cov,
            "is_success": cov > SUCCESS_COVERAGE,
            "block_pose": pose,
            "agent_pos": self.sim.agent_pos,
            "n_contacts": self.sim.n_contacts,
            # pymunk's angle is not wrapped, so this is the net turn since reset (rad).
            "block_rotation": float(self.sim.block.angle) - self._start_angle,
        }

    def get_state(self) -> np.ndarray:
        return self.sim.state

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._draw(self.render_size)
