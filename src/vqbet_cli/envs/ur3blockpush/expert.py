"""The scripted UR3 BlockPush expert: for each block in its order, line up behind the block
on the line from the block to its goal, push along that line until the block's centre is
near the goal's, back off, and go on to the other block.

It acts from the observation alone (effector and blocks); its memory is the phase and which
block it is on. Its order (the mode) is drawn uniformly; its speed once per episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vqbet_cli.envs.ur3blockpush.env import GOALS, MAX_ACTION, N_MODES
from vqbet_cli.envs.ur3blockpush.scene import BLOCK_HALF, PUSHER_RADIUS

SPEED_RANGE = (0.008, 0.012)  # metres per step, drawn once per episode
CONTACT = BLOCK_HALF + PUSHER_RADIUS  # rod centre to block centre when touching a face
APPROACH = CONTACT + 0.015  # where to line up, behind the block's centre
LINED_UP = 0.006  # close enough to the approach point to start pushing
LATERAL_EXIT = 0.016  # off the push line by this much: line up again
LATERAL_GAIN = 0.8
STOP_DISTANCE = 0.015  # the goal counts from 0.05; aiming closer leaves a margin
RETREAT = 0.06  # how far to back off from a pushed block
CLEARANCE = CONTACT + 0.03  # keep-out radius around a block's centre while moving past it


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(*v))
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


def _passes_near(a: np.ndarray, b: np.ndarray, centre: np.ndarray, radius: float) -> bool:
    """Whether the segment ab passes within `radius` of `centre`."""
    ab = b - a
    t = float(np.clip(np.dot(centre - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.hypot(*(a + t * ab - centre))) < radius


class UR3BlockPushOracle:
    """Pushes block `order[0]` into its goal, then block `order[1]`."""

    def __init__(self, mode: int, rng: np.random.Generator, noise: float = 0.0) -> None:
        self.mode = int(mode)
        self.order = (self.mode, 1 - self.mode)
        self.rng = rng
        self.noise = float(noise)
        self.speed = float(rng.uniform(*SPEED_RANGE))
        self.stage = 0
        self.phase = "approach"
        self._retreat_from: np.ndarray | None = None
        self._detour: np.ndarray | None = None

    def reset(self, obs: np.ndarray) -> None:
        self.stage, self.phase, self._retreat_from, self._detour = 0, "approach", None, None

    def act(self, obs: np.ndarray) -> np.ndarray:
        move = self._move(np.asarray(obs, dtype=np.float64))
        self.clean_action = move.astype(np.float32)
        if self.noise > 0:
            move = move + self.rng.normal(0.0, self.noise, size=2) * MAX_ACTION
        return np.clip(move, -MAX_ACTION, MAX_ACTION).astype(np.float32)

    def _move(self, obs: np.ndarray) -> np.ndarray:
        tip = obs[0:2]
        blocks = (obs[2:4], obs[4:6])
        if self.stage >= 2:
            return np.zeros(2)
        index = self.order[self.stage]
        block, goal = blocks[index], np.asarray(GOALS[index])
        other = blocks[1 - index]
        along = _unit(goal - block)
        normal = np.array([-along[1], along[0]])
        if self.phase == "retreat":
            assert self._retreat_from is not None
            away = tip - self._retreat_from
            if float(np.hypot(*away)) >= RETREAT:
                self.stage, self.phase = self.stage + 1, "approach"
                return self._move(obs)
            return self._toward(tip, tip + _unit(away if np.hypot(*away) > 1e-6 else -along))
        if float(np.hypot(*(goal - block))) <= STOP_DISTANCE:
            self.phase, self._retreat_from = "retreat", tip.copy()
            return self._toward(tip, tip - along)
        lateral = float(np.dot(tip - block, normal))
        behind = float(np.dot(block - tip, along))
        if self.phase == "push":
            if abs(lateral) > LATERAL_EXIT or behind < CONTACT * 0.5:
                self.phase = "approach"
            else:
                # Along the line, drawn back onto the line through the block's centre.
                slow = min(1.0, float(np.hypot(*(goal - block))) / 0.04 + 0.3)
                step = self.speed * slow * along - LATERAL_GAIN * lateral * normal
                return self._clip(step)
        aim = block - APPROACH * along
        if float(np.hypot(*(aim - tip))) <= LINED_UP:
            self.phase, self._detour = "push", None
            return self._move(obs)
        return self._toward(tip, self._waypoint(tip, aim, block, other))

    def _waypoint(
        self, tip: np.ndarray, aim: np.ndarray, block: np.ndarray, other: np.ndarray
    ) -> np.ndarray:
        """The next point on the way to `aim`: the aim itself, or a point beside whichever
        block lies on the straight way there (kept until reached, so that the way round
        does not flip sides)."""
        if self._detour is not None:
            if float(np.hypot(*(self._detour - tip))) > LINED_UP:
                return self._detour
            self._detour = None
        # The block being lined up for is passed closer: the aim itself is near it.
        for centre, radius in ((block, CONTACT + 0.008), (other, CLEARANCE)):
            if _passes_near(tip, aim, centre, radius):
                travel = _unit(aim - tip)
                side = np.array([-travel[1], travel[0]])
                if np.dot(tip - centre, side) < 0:
                    side = -side
                self._detour = centre + side * (radius + 0.02)
                return self._detour
        return aim

    def _toward(self, tip: np.ndarray, point: np.ndarray) -> np.ndarray:
        return self._clip(point - tip)

    def _clip(self, step: np.ndarray) -> np.ndarray:
        norm = float(np.hypot(*step))
        return step * (self.speed / norm) if norm > self.speed else step


def make_expert(env: Any, rng: np.random.Generator, noise: float = 0.0) -> UR3BlockPushOracle:
    """Choose which block goes first uniformly with `rng`, and return an oracle for it (with
    its own generator seeded from `rng`, so its speed and noise are not the scene's draws)."""
    mode = int(rng.integers(N_MODES))
    return UR3BlockPushOracle(mode, np.random.default_rng(int(rng.integers(2**63))), noise)
