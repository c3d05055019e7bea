"""BlockPush: push two square blocks into two targets, in any of 4 orders (after IBC's
multimodal BlockPush, as used by VQ-BeT).

A top-down 2-D scene in pymunk. Two blocks (edge 0.04 m) start in front of a round pusher;
two targets lie beyond them. A block is "in" a target when its centre is within
GOAL_DISTANCE (0.04 m) of the target's centre. The episode succeeds once both blocks have
been placed, each in its own target; which block went first and into which target is the
episode's mode (4 modes, see `mode_name`).

Units are metres, radians and seconds in everything public. World axes: x from 0.1 to 0.7
and y from -0.5 to 0.5 bound the pusher's target (WORKSPACE); blocks start at y < 0, targets
lie at y > 0 and the pusher starts behind the blocks at PUSHER_START.

Action: (dx, dy) in metres, the move of the pusher's *target* in one 0.1 s control step.
Each component is clipped to [-MAX_ACTION, MAX_ACTION] and the target to WORKSPACE; within
the step the pusher follows the target with a PD law over 10 physics substeps of 0.01 s,
reaching ~97% of a step move.

Observation (float32, OBS_DIM = 16, names in OBS_FIELDS):

    0-2   block0 x, y, yaw        6-8   target0 x, y, yaw      12-13 pusher x, y
    3-5   block1 x, y, yaw        9-11  target1 x, y, yaw      14-15 pusher target x, y

Yaws are wrapped to (-pi/4, pi/4]: a square looks the same every quarter turn. Target yaws
are observed but play no part in success.

Placements are sticky events: the first time block b is in target t while neither b nor t
has been used, (b, t) is appended to `info["placements"]`; a placed block knocked out later
stays placed. Reward on every step is n_placed / 2. The episode terminates on success and
truncates after `max_steps` steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import pymunk

from vqbet_cli.envs.options import checked_action, checked_render_mode, reset_state

OBS_FIELDS = [
    "block0_x",
    "block0_y",
    "block0_yaw",
    "block1_x",
    "block1_y",
    "block1_yaw",
    "target0_x",
    "target0_y",
    "target0_yaw",
    "target1_x",
    "target1_y",
    "target1_yaw",
    "pusher_x",
    "pusher_y",
    "pusher_target_x",
    "pusher_target_y",
]
OBS_DIM = 16
ACTION_DIM = 2
N_MODES = 4
MAX_STEPS = 350
CONTROL_HZ = 10
SIM_HZ = 100
GOAL_DISTANCE = 0.04

BLOCK_SIZE = 0.04
BLOCK_MASS = 0.01
PUSHER_RADIUS = 0.012
MAX_ACTION = 0.1
WORKSPACE = ((0.1, 0.7), (-0.5, 0.5))  # (x range, y range) of the pusher's target
PUSHER_START = (0.4, -0.45)
BLOCK_X, BLOCK_Y = (0.3, 0.5), (-0.35, -0.05)
TARGET_X, TARGET_Y = (0.3, 0.5), (0.05, 0.35)
START_YAW = math.pi / 4  # start yaws of blocks and targets ~ U(-START_YAW, START_YAW)
MIN_BLOCK_SEPARATION = 0.1
MIN_TARGET_SEPARATION = 0.12

# The floor, emulated: pymunk has no friction against a ground plane. Every substep a block
# loses up to LIN_DECEL * dt of speed (Coulomb sliding friction, mu * g with mu ~ 0.3) and
# ANG_DECEL * dt of spin, and both decay by DAMPING per second on top, so an unpushed block
# stops rather than drifting: from 0.3 m/s within 0.09 s (~1 cm), from 1 m/s within 0.21 s.
LIN_DECEL = 3.0  # m/s^2
ANG_DECEL = 60.0  # rad/s^2
DAMPING = 4.0  # 1/s
# Extra rotational inertia damps the spin a point push gives a light block (IBC does this).
INERTIA_SCALE = 3.0
BLOCK_FRICTION = 0.5  # pymunk multiplies the two shapes': block-block 0.25, block-pusher 0.5
PUSHER_FRICTION = 1.0
# Pusher PD gains: from rest it covers ~97% of a step move within one 0.1 s control step
# and lags a steady 0.035 m/step motion by ~1 mm, without overshoot.
K_P, K_V = 2500.0, 90.0

# pymunk works in millimetres here: its collision slop (0.1 units) and other absolute
# tolerances would be 0.1 m, i.e. larger than a block, in metres.
_MM = 1000.0


def wrap_yaw(yaw: float) -> float:
    """Yaw folded into (-pi/4, pi/4], a square's yaw up to its 90-degree symmetry."""
    quarter = math.pi / 2
    return math.pi / 4 - ((math.pi / 4 - yaw) % quarter)


def mode_name(mode: int) -> str:
    """Human-readable order of a mode, e.g. mode 1 -> 'b0->t1, b1->t0'; -1 -> 'none'."""
    if mode == -1:
        return "none"
    if not 0 <= mode < N_MODES:
        raise ValueError(f"mode must be -1 or 0..{N_MODES - 1}, not {mode}")
    block, target = divmod(int(mode), 2)
    return f"b{block}->t{target}, b{1 - block}->t{1 - target}"


def placement_mode(placements: Sequence[Sequence[int]]) -> int:
    """The mode of a placement list: 2 * first block + first target, or -1 when empty."""
    if not placements:
        return -1
    block, target = placements[0]
    return 2 * int(block) + int(target)


def _sample_pair(
    rng: np.random.Generator,
    xs: tuple[float, float],
    ys: tuple[float, float],
    min_distance: float,
) -> np.ndarray:
    """Two positions (2, 2) uniform in the box, redrawn until at least min_distance apart."""
    while True:
        points = np.stack(
            [rng.uniform(xs[0], xs[1], size=2), rng.uniform(ys[0], ys[1], size=2)], axis=-1
        )
        if np.hypot(*(points[0] - points[1])) >= min_distance:
            return points


def sample_start_state(rng: np.random.Generator) -> np.ndarray:
    """A start state (the `get_state` layout) drawn from rng.

    Draw order: block positions (redrawn until >= 0.1 m apart), block yaws, target
    positions (redrawn until >= 0.12 m apart), target yaws. The pusher and its target start
    at PUSHER_START.
    """
    blocks = _sample_pair(rng, BLOCK_X, BLOCK_Y, MIN_BLOCK_SEPARATION)
    block_yaws = rng.uniform(-START_YAW, START_YAW, size=2)
    targets = _sample_pair(rng, TARGET_X, TARGET_Y, MIN_TARGET_SEPARATION)
    target_yaws = rng.uniform(-START_YAW, START_YAW, size=2)
    return np.array(
        [
            *blocks[0],
            block_yaws[0],
            *blocks[1],
            block_yaws[1],
            *targets[0],
            target_yaws[0],
            *targets[1],
            target_yaws[1],
            *PUSHER_START,
            *PUSHER_START,
        ],
        dtype=np.float64,
    )


class BlockPushSim:
    """The bare physics: two blocks and a kinematic pusher, in millimetres inside."""

    def __init__(self) -> None:
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.pusher = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        pusher_shape = pymunk.Circle(self.pusher, PUSHER_RADIUS * _MM)
        pusher_shape.friction = PUSHER_FRICTION
        self.space.add(self.pusher, pusher_shape)
        edge = BLOCK_SIZE * _MM
        moment = INERTIA_SCALE * pymunk.moment_for_box(BLOCK_MASS, (edge, edge))
        self.blocks: list[pymunk.Body] = []
        for _ in range(2):
            body = pymunk.Body(BLOCK_MASS, moment)
            shape = pymunk.Poly.create_box(body, (edge, edge))
            shape.friction = BLOCK_FRICTION
            self.space.add(body, shape)
            self.blocks.append(body)
        self.target = np.array(PUSHER_START, dtype=np.float64)

    def set_state(self, state: Sequence[float]) -> None:
        """Place blocks and pusher from a `get_state` vector (targets are not physical)."""
        s = [float(v) for v in state]
        for i, body in enumerate(self.blocks):
            x, y, yaw = s[3 * i : 3 * i + 3]
            body.angle = yaw
            body.position = (x * _MM, y * _MM)
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
        self.pusher.position = (s[12] * _MM, s[13] * _MM)
        self.pusher.velocity = (0.0, 0.0)
        self.target = np.array(s[14:16], dtype=np.float64)
        self.space.reindex_shapes_for_body(self.pusher)
        for body in self.blocks:
            self.space.reindex_shapes_for_body(body)

    def step(self, target: Sequence[float]) -> None:
        """One control step: the pusher tracks `target` (metres) over the substeps."""
        dt = 1.0 / SIM_HZ
        tx, ty = float(target[0]) * _MM, float(target[1]) * _MM
        lin_dv = LIN_DECEL * _MM * dt
        ang_dv = ANG_DECEL * dt
        keep = math.exp(-DAMPING * dt)
        pusher, blocks, space = self.pusher, self.blocks, self.space
        for _ in range(SIM_HZ // CONTROL_HZ):
            pos, vel = pusher.position, pusher.velocity
            vx = vel.x + (K_P * (tx - pos.x) - K_V * vel.x) * dt
            vy = vel.y + (K_P * (ty - pos.y) - K_V * vel.y) * dt
            pusher.velocity = (vx, vy)
            # Floor friction on the velocities the last contact solve left, before this
            # substep moves the blocks with them.
            for body in blocks:
                v = body.velocity
                speed = math.hypot(v.x, v.y)
                if speed > 0.0:
                    scale = keep * max(0.0, speed - lin_dv) / speed
                    body.velocity = (v.x * scale, v.y * scale)
                w = body.angular_velocity
                if w != 0.0:
                    body.angular_velocity = keep * math.copysign(max(0.0, abs(w) - ang_dv), w)
            space.step(dt)

    def block_pose(self, i: int) -> tuple[float, float, float]:
        body = self.blocks[i]
        pos = body.position
        return pos.x / _MM, pos.y / _MM, body.angle

    @property
    def pusher_pos(self) -> tuple[float, float]:
        pos = self.pusher.position
        return pos.x / _MM, pos.y / _MM

    def block_speeds(self) -> np.ndarray:
        """(linear m/s, angular rad/s) of each block, (2, 2)."""
        return np.array(
            [[abs(b.velocity) / _MM, abs(b.angular_velocity)] for b in self.blocks],
            dtype=np.float64,
        )


class BlockPushEnv(gym.Env):
    """Gymnasium BlockPush with the 16-number state observation (see the module docstring).

    reset(seed=S) draws the scene from np.random.default_rng(S); reset(options={"state": s})
    starts from a 16-number `get_state` vector instead.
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
        # Blocks can be pushed past the pusher's workspace (by the contact distance plus at
        # most ~0.1 m of sliding); the box is a loose bound on what is reachable.
        self.observation_space = gym.spaces.Box(-2.0, 2.0, shape=(OBS_DIM,), dtype=np.float32)
        self.action_space = gym.spaces.Box(
            -MAX_ACTION, MAX_ACTION, shape=(ACTION_DIM,), dtype=np.float32
        )
        self.sim = BlockPushSim()
        self.targets = np.zeros((2, 3), dtype=np.float64)
        self.placements: list[list[int]] = []
        self._steps = 0
        self._assignment: list[int] | None = None  # commanded targets of blocks 0, 1 (goals.py)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        from vqbet_cli.envs.blockpush.goals import assignment

        self._assignment = assignment(options) if options and "assignment" in options else None
        state = reset_state(options, OBS_DIM, seed, self.np_random, sample_start_state)
        self.sim = BlockPushSim()
        self.sim.set_state(state)
        self.targets = state[6:12].reshape(2, 3).copy()
        self.placements = []
        self._steps = 0
        self._update_placements()
        return self._observation(), self._info()

    def step(
        self, action: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        what = f"a BlockPush action is {ACTION_DIM} finite numbers (dx, dy in metres)"
        a = checked_action(action, ACTION_DIM, what)
        (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE
        target = self.sim.target
        target[0] = min(max(target[0] + min(max(a[0], -MAX_ACTION), MAX_ACTION), x_lo), x_hi)
        target[1] = min(max(target[1] + min(max(a[1], -MAX_ACTION), MAX_ACTION), y_lo), y_hi)
        self.sim.step(target)
        self._steps += 1
        in_now = self._update_placements()
        info = self._info(in_now)
        n_placed = len(self.placements)
        terminated = n_placed == 2
        truncated = self._steps >= self.max_steps and not terminated
        return self._observation(), n_placed / 2.0, terminated, truncated, info

    def _in_target(self) -> list[list[bool]]:
        """in_target[b][t]: block b's centre within GOAL_DISTANCE of target t's."""
        rows = []
        for b in range(2):
            x, y, _ = self.sim.block_pose(b)
            rows.append(
                [
                    math.hypot(x - self.targets[t, 0], y - self.targets[t, 1]) <= GOAL_DISTANCE
                    for t in range(2)
                ]
            )
        return rows

    def _update_placements(self) -> list[list[bool]]:
        in_now = self._in_target()
        used_blocks = {p[0] for p in self.placements}
        used_targets = {p[1] for p in self.placements}
        for b in range(2):
            for t in range(2):
                if in_now[b][t] and b not in used_blocks and t not in used_targets:
                    self.placements.append([b, t])
                    used_blocks.add(b)
                    used_targets.add(t)
        return in_now

    def _observation(self) -> np.ndarray:
        b0, b1 = self.sim.block_pose(0), self.sim.block_pose(1)
        t = self.targets
        return np.array(
            [
                b0[0],
                b0[1],
                wrap_yaw(b0[2]),
                b1[0],
                b1[1],
                wrap_yaw(b1[2]),
                t[0, 0],
                t[0, 1],
                wrap_yaw(t[0, 2]),
                t[1, 0],
                t[1, 1],
                wrap_yaw(t[1, 2]),
                *self.sim.pusher_pos,
                *self.sim.target,
            ],
            dtype=np.float32,
        )

    def _info(self, in_now: list[list[bool]] | None = None) -> dict[str, Any]:
        in_now = in_now if in_now is not None else self._in_target()
        # Blocks in distinct targets: the better of the two one-to-one pairings.
        now = max(int(in_now[0][0]) + int(in_now[1][1]), int(in_now[0][1]) + int(in_now[1][0]))
        n_placed = len(self.placements)
        info = {
            "placements": [list(p) for p in self.placements],
            "n_placed": n_placed,
            "mode": placement_mode(self.placements),
            "is_success": n_placed == 2,
            "blocks_in_target_now": now,
        }
        if self._assignment is not None:
            from vqbet_cli.envs.blockpush.goals import commanded_placed

            placed = commanded_placed(self._assignment, self.placements)
            info["commanded_placed"] = placed
            info["commanded_success"] = placed == 2
        return info

    def get_state(self) -> np.ndarray:
        """The scene as 16 float64 numbers in the observation's order (OBS_FIELDS), with the
        blocks' and targets' yaws unwrapped; `reset(options={"state": ...})` restores it
        (blocks at rest, placements cleared)."""
        b0, b1 = self.sim.block_pose(0), self.sim.block_pose(1)
        return np.array(
            [*b0, *b1, *self.targets.reshape(-1), *self.sim.pusher_pos, *self.sim.target],
            dtype=np.float64,
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from vqbet_cli.envs.blockpush.render import render_blockpush

        return render_blockpush(self.get_state(), size=self.render_size)
