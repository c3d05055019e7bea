"""The scripted BlockPush expert: a phase machine in the manner of IBC's oracle.

For each (block, target) pair of its mode, in order, the oracle:

1. plans a path for the block to the target, around the other block and (for the first
   block) around the other target, so that no block enters the wrong target on the way;
2. approaches: moves the pusher to a point APPROACH_DISTANCE behind the block, on the line
   from the block to the next point of its path, detouring around both blocks;
3. pushes along that line, steering the pusher back onto the line through the block's
   centre (a centred push also turns the block's face square to the push) and slowing
   down near the target; when the block has drifted so far off the line that the pusher
   would no longer push through its centre, it goes back to approaching;
4. once the block's centre is within STOP_DISTANCE of the target's, backs off and starts
   the next pair.

It acts from the observation alone; its only memory is the phase and the block path.
"""

from __future__ import annotations

import heapq
import math
from typing import Any

import numpy as np

from vqbet_cli.envs.blockpush.env import (
    BLOCK_SIZE,
    MAX_ACTION,
    N_MODES,
    PUSHER_RADIUS,
    WORKSPACE,
    BlockPushEnv,
    placement_mode,
)

SPEED_RANGE = (0.03, 0.035)  # metres per step, drawn once per episode
STOP_DISTANCE = 0.015  # the target counts from 0.04; aiming closer leaves a margin
APPROACH_DISTANCE = 0.055  # pusher centre behind the block centre when lining up
LOOKAHEAD = 0.05  # pure-pursuit distance along the block's path
# Keep-out radii around centres: pusher around a block (half diagonal + pusher radius +
# a margin), block around the other block, block around the target it must not enter.
PUSHER_CLEARANCE = BLOCK_SIZE / math.sqrt(2) + PUSHER_RADIUS + 0.006
BLOCK_CLEARANCE = 0.09
TARGET_CLEARANCE = 0.04 + 0.045
# Push line tolerances (metres of pusher offset from the line through the block's centre):
# start pushing inside ENTER, give up and re-approach beyond EXIT.
LATERAL_ENTER = 0.01
LATERAL_EXIT = 0.022
LATERAL_GAIN = 0.6
RETREAT_DISTANCE = 0.07
REPLAN_DEVIATION = 0.03
# False: push or approach is decided from this step's geometry alone, with no memory of the
# phase (a variant measured in docs/results.md; the demos of zoo:blockpush keep it True).
PHASE_HYSTERESIS = True
_BLOCK_BOUNDS = ((0.15, 0.65), (-0.45, 0.45))

Point = tuple[float, float]
Disc = tuple[float, float, float]


def _dist(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _segment_hits(a: Point, b: Point, disc: Disc) -> bool:
    """Whether segment ab passes strictly inside the disc."""
    cx, cy, r = disc
    abx, aby = b[0] - a[0], b[1] - a[1]
    ab2 = abx * abx + aby * aby
    t = 0.0 if ab2 == 0.0 else ((cx - a[0]) * abx + (cy - a[1]) * aby) / ab2
    t = min(1.0, max(0.0, t))
    dx, dy = a[0] + t * abx - cx, a[1] + t * aby - cy
    return dx * dx + dy * dy < r * r


def _in_bounds(p: Point, bounds: tuple[tuple[float, float], tuple[float, float]]) -> bool:
    (x0, x1), (y0, y1) = bounds
    return x0 <= p[0] <= x1 and y0 <= p[1] <= y1


def plan_path(
    start: Point,
    goal: Point,
    discs: list[Disc],
    bounds: tuple[tuple[float, float], tuple[float, float]],
    ring: int = 12,
) -> list[Point]:
    """Shortest polyline from start to goal (start excluded) that stays out of the discs.

    A visibility graph over points ringed around each disc. A disc that already holds the
    start or the goal is shrunk to just exclude it, so being close to an obstacle never
    makes the goal unreachable. Without a path the goal is returned as the only waypoint.
    """
    discs = [
        (cx, cy, min(r, _dist(start, (cx, cy)) - 1e-4, _dist(goal, (cx, cy)) - 1e-4))
        for cx, cy, r in discs
    ]
    discs = [d for d in discs if d[2] > 0.0]
    if not any(_segment_hits(start, goal, d) for d in discs):
        return [goal]
    # A ring polygon whose edges stay outside its disc: inradius > r.
    stretch = 1.03 / math.cos(math.pi / ring)
    nodes: list[Point] = [start, goal]
    for cx, cy, r in discs:
        for k in range(ring):
            angle = 2 * math.pi * k / ring
            p = (cx + stretch * r * math.cos(angle), cy + stretch * r * math.sin(angle))
            if _in_bounds(p, bounds) and all(_dist(p, (d[0], d[1])) >= d[2] for d in discs):
                nodes.append(p)
    n = len(nodes)
    best = [math.inf] * n
    prev = [-1] * n
    best[0] = 0.0
    heap = [(0.0, 0)]
    done = [False] * n
    while heap:
        cost, i = heapq.heappop(heap)
        if done[i]:
            continue
        done[i] = True
        if i == 1:
            break
        for j in range(1, n):
            if done[j]:
                continue
            step = _dist(nodes[i], nodes[j])
            if cost + step >= best[j]:
                continue
            if any(_segment_hits(nodes[i], nodes[j], d) for d in discs):
                continue
            best[j] = cost + step
            prev[j] = i
            heapq.heappush(heap, (best[j], j))
    if prev[1] == -1:
        return [goal]
    path = []
    i = 1
    while i != 0:
        path.append(nodes[i])
        i = prev[i]
    return path[::-1]


def _closest_on_path(path: list[Point], position: Point) -> tuple[float, int, float]:
    """(distance, segment k, fraction t along it) of the path point closest to position."""
    best_d, best_seg, best_t = math.inf, 0, 0.0
    for k in range(len(path) - 1):
        a, b = path[k], path[k + 1]
        abx, aby = b[0] - a[0], b[1] - a[1]
        ab2 = abx * abx + aby * aby
        t = 0.0 if ab2 == 0 else ((position[0] - a[0]) * abx + (position[1] - a[1]) * aby) / ab2
        t = min(1.0, max(0.0, t))
        d = _dist(position, (a[0] + t * abx, a[1] + t * aby))
        if d < best_d:
            best_d, best_seg, best_t = d, k, t
    return best_d, best_seg, best_t


def _lookahead_point(path: list[Point], position: Point, distance: float) -> tuple[Point, float]:
    """The point `distance` further along the polyline than position's closest point, and
    how far along the polyline the closest point is from the path's end."""
    _, best_seg, best_t = _closest_on_path(path, position)
    a, b = path[best_seg], path[best_seg + 1]
    seg_len = _dist(a, b)
    remaining = (1.0 - best_t) * seg_len + sum(
        _dist(path[k], path[k + 1]) for k in range(best_seg + 1, len(path) - 1)
    )
    left = distance + best_t * seg_len
    k = best_seg
    while k < len(path) - 1:
        seg = _dist(path[k], path[k + 1])
        if left <= seg:
            f = left / seg if seg > 0 else 0.0
            a, b = path[k], path[k + 1]
            return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])), remaining
        left -= seg
        k += 1
    return path[-1], remaining


def _path_deviation(path: list[Point], position: Point) -> float:
    return _closest_on_path(path, position)[0]


class BlockPushOracle:
    """Pushes block `mode // 2` into target `mode % 2`, then the other block into the other
    target. `act` returns the (dx, dy) pusher-target move in metres, float32."""

    def __init__(
        self,
        mode: int,
        rng: np.random.Generator,
        noise: float = 0.0,
        aim_offsets: dict[int, Point] | None = None,
    ) -> None:
        if not 0 <= mode < N_MODES:
            raise ValueError(f"mode must be 0..{N_MODES - 1}, not {mode}")
        if not (noise >= 0 and math.isfinite(noise)):
            raise ValueError(f"noise must be a finite number >= 0, not {noise}")
        self.mode = int(mode)
        self.rng = rng
        self.noise = float(noise)
        self.speed = SPEED_RANGE[1]
        # Per stage (0: first pair, 1: second), a deliberate aiming error: the block is
        # pushed to its target's centre plus this offset (MistakenOracle's wrong pushes).
        self.aim_offsets = dict(aim_offsets or {})
        self._stage = 0
        self._phase = "approach"
        self._path: list[Point] | None = None

    def reset(self, obs: np.ndarray) -> None:
        self.speed = float(self.rng.uniform(*SPEED_RANGE))
        self._stage = 0
        self._phase = "approach"
        self._path = None

    def take_over(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """Finish an episode someone else began (`vqbet data collect --takeover`): the pairs
        already placed (`info["placements"]`) stay done, and a placed first pair fixes the
        mode, so the episode's mode is the one the environment will report."""
        self.reset(obs)
        placements = info.get("placements", [])
        if placements:
            self.mode = placement_mode(placements)
        self._stage = min(len(placements), 2)

    def pair_of(self, stage: int) -> tuple[int, int]:
        """(block, target) of pair `stage` (0 or 1) in this oracle's mode."""
        block, target = divmod(self.mode, 2)
        return (block, target) if stage == 0 else (1 - block, 1 - target)

    def _pair(self) -> tuple[int, int]:
        return self.pair_of(self._stage)

    def aim_point(self, stage: int, targets: list[Point]) -> Point:
        """Where pair `stage`'s block is pushed to: its target's centre plus any aim offset."""
        target = self.pair_of(stage)[1]
        dx, dy = self.aim_offsets.get(stage, (0.0, 0.0))
        return (targets[target][0] + dx, targets[target][1] + dy)

    @property
    def stage(self) -> int:
        """The pair being worked on: 0, 1, or 2 once both are done."""
        return self._stage

    @property
    def phase(self) -> str:
        """approach, push or retreat."""
        return self._phase

    def act(self, obs: np.ndarray) -> np.ndarray:
        o = [float(v) for v in np.asarray(obs).reshape(-1)]
        blocks: list[Point] = [(o[0], o[1]), (o[3], o[4])]
        yaws = (o[2], o[5])
        targets: list[Point] = [(o[6], o[7]), (o[9], o[10])]
        pusher: Point = (o[12], o[13])
        pusher_target: Point = (o[14], o[15])
        want = self._desired_pusher(blocks, yaws, targets, pusher)
        action = np.array(
            [want[0] - pusher_target[0], want[1] - pusher_target[1]], dtype=np.float64
        )
        action = np.clip(action, -MAX_ACTION, MAX_ACTION)
        # What the oracle meant before its noise: `data collect --record-clean` stores this.
        self.clean_action = action.astype(np.float32)
        if self.noise > 0:
            action = action + self.rng.normal(0.0, self.noise, size=2)
        return action.astype(np.float32)

    def _desired_pusher(
        self, blocks: list[Point], yaws: tuple[float, float], targets: list[Point], p: Point
    ) -> Point:
        """Where the pusher should be after this step."""
        while self._stage < 2:
            block, target = self._pair()
            if self._phase == "retreat":
                away = _dist(p, blocks[block])
                if away < RETREAT_DISTANCE:
                    return self._toward(p, blocks[block], -self.speed)
                self._stage += 1
                self._phase = "approach"
                self._path = None
                continue
            goal = self.aim_point(self._stage, targets)
            if _dist(blocks[block], goal) < STOP_DISTANCE:
                self._phase = "retreat"
                continue
            return self._push_pair(blocks, yaws, goal, p, block, targets[1 - target])
        return p

    @staticmethod
    def _toward(p: Point, goal: Point, step: float) -> Point:
        """p moved `step` towards goal (away from it when negative), not past it."""
        d = _dist(p, goal)
        if d < 1e-9:
            return p
        s = min(step, d) / d
        return (p[0] + s * (goal[0] - p[0]), p[1] + s * (goal[1] - p[1]))

    def _push_pair(
        self,
        blocks: list[Point],
        yaws: tuple[float, float],
        goal: Point,
        p: Point,
        block: int,
        other_target: Point,
    ) -> Point:
        b = blocks[block]
        if self._path is None or _path_deviation(self._path, b) > REPLAN_DEVIATION:
            discs: list[Disc] = [(*blocks[1 - block], BLOCK_CLEARANCE)]
            if self._stage == 0:
                discs.append((*other_target, TARGET_CLEARANCE))
            self._path = [b, *plan_path(b, goal, discs, _BLOCK_BOUNDS)]
        sub, remaining = _lookahead_point(self._path, b, LOOKAHEAD)
        if remaining < LOOKAHEAD:
            sub = goal
        dl = _dist(sub, b)
        if dl < 1e-9:
            return p
        dx, dy = (sub[0] - b[0]) / dl, (sub[1] - b[1]) / dl
        nx, ny = -dy, dx
        # Half extent of the block seen along the push direction, plus the pusher.
        rel_yaw = yaws[block] - math.atan2(dy, dx)
        half = BLOCK_SIZE / 2 * (abs(math.cos(rel_yaw)) + abs(math.sin(rel_yaw)))
        contact = half + PUSHER_RADIUS
        rx, ry = p[0] - b[0], p[1] - b[1]
        lon, lat = rx * dx + ry * dy, rx * nx + ry * ny
        if not PHASE_HYSTERESIS:
            behind = -(APPROACH_DISTANCE + 0.03) < lon < -(BLOCK_SIZE / 2 + PUSHER_RADIUS) + 0.006
            self._phase = "push" if abs(lat) < LATERAL_EXIT and behind else "approach"
        elif self._phase == "approach":
            if abs(lat) < LATERAL_ENTER and -(APPROACH_DISTANCE + 0.015) < lon < -contact + 0.004:
                self._phase = "push"
        elif (
            abs(lat) > LATERAL_EXIT
            or lon > -(BLOCK_SIZE / 2 + PUSHER_RADIUS) + 0.006
            or lon < -(APPROACH_DISTANCE + 0.03)
        ):
            self._phase = "approach"
        if self._phase == "push":
            to_goal = _dist(b, goal)
            v = min(self.speed, max(0.006, 0.6 * (to_goal - STOP_DISTANCE / 2)))
            # Forward along the line, and back towards the line through the block's centre.
            return (
                p[0] + v * dx - LATERAL_GAIN * lat * nx,
                p[1] + v * dy - LATERAL_GAIN * lat * ny,
            )
        approach = (b[0] - APPROACH_DISTANCE * dx, b[1] - APPROACH_DISTANCE * dy)
        discs = [(*c, PUSHER_CLEARANCE) for c in blocks]
        waypoint = plan_path(p, approach, discs, WORKSPACE)[0]
        return self._toward(p, waypoint, self.speed)


MISTAKE_SIZE = (0.05, 0.10)  # metres between a wrong aim point and the target's centre


class MistakenOracle:
    """Demos of recovery: an oracle that, in a share `mistakes` of its pairs, pushes the
    block to a wrong spot near the target (MISTAKE_SIZE away, in a random direction), and a
    correct oracle that watches every step, takes over once the wrong push is done and
    brings the block back. Every recorded action (`label_action`) is the correct oracle's,
    with the same noise as the executed one, so the demos never show a mistake being made,
    only states after one and the way out of them.

    Same `mode`, `reset`, `act`, `clean_action` as BlockPushOracle.
    """

    def __init__(
        self, mode: int, rng: np.random.Generator, noise: float = 0.0, mistakes: float = 0.0
    ) -> None:
        if not 0.0 <= mistakes <= 1.0:
            raise ValueError(f"mistakes must be a share between 0 and 1, not {mistakes}")
        self.mode = int(mode)
        self.noise = float(noise)
        self.rng = rng
        offsets: dict[int, Point] = {}
        for stage in (0, 1):
            if rng.random() < mistakes:
                angle = rng.uniform(0.0, 2 * math.pi)
                size = rng.uniform(*MISTAKE_SIZE)
                offsets[stage] = (size * math.cos(angle), size * math.sin(angle))
        seed = int(rng.integers(2**63))
        self.truth = BlockPushOracle(mode, np.random.default_rng(seed), 0.0)
        self.actor = BlockPushOracle(mode, np.random.default_rng(seed), 0.0, offsets)
        self._handed_over = not offsets

    @property
    def mistaken_stages(self) -> list[int]:
        """The pairs (0, 1) whose push goes wrong on purpose."""
        return sorted(self.actor.aim_offsets)

    @property
    def handed_over(self) -> bool:
        """Whether the correct oracle has taken over (always, without a mistake)."""
        return self._handed_over

    def reset(self, obs: np.ndarray) -> None:
        self.truth.reset(obs)
        self.actor.reset(obs)  # the same seed: the same speed as the correct oracle
        # A wrong spot must not be in (or near) the other target, where the env would count
        # a placement of the other mode, nor outside the area blocks can be pushed in.
        o = np.asarray(obs, dtype=np.float64).reshape(-1)
        targets = [(o[6], o[7]), (o[9], o[10])]
        for stage in list(self.actor.aim_offsets):
            aim = self.actor.aim_point(stage, targets)
            other = targets[1 - self.actor.pair_of(stage)[1]]
            if _dist(aim, other) < TARGET_CLEARANCE or not _in_bounds(aim, _BLOCK_BOUNDS):
                del self.actor.aim_offsets[stage]
        self._handed_over = not self.actor.aim_offsets

    def act(self, obs: np.ndarray) -> np.ndarray:
        label = self.truth.act(obs)
        executed = label
        if not self._handed_over:
            executed = self.actor.act(obs)
            # The wrong push is over when the actor backs off the block it misplaced.
            if self.actor.phase == "retreat" and self.actor.stage in self.mistaken_stages:
                self._handed_over = True
        self.clean_action = label
        jitter = self.rng.normal(0.0, self.noise, size=2) if self.noise > 0 else np.zeros(2)
        self.label_action = (label + jitter).astype(np.float32)
        return (executed + jitter).astype(np.float32)


def make_expert(
    env: BlockPushEnv, rng: np.random.Generator, noise: float = 0.0, mistakes: float = 0.0
) -> BlockPushOracle | MistakenOracle:
    """Choose one of the 4 modes uniformly with `rng`, and return an oracle for it.

    The oracle gets its own generator seeded from `rng`: callers seed `rng` like the
    environment's reset, and drawing the speed and noise from the same stream would tie them
    to the scene's own random numbers.
    """
    mode = int(rng.integers(N_MODES))
    expert_rng = np.random.default_rng(int(rng.integers(2**63)))
    if mistakes > 0:
        return MistakenOracle(mode, expert_rng, noise, mistakes)
    return BlockPushOracle(mode, expert_rng, noise)
