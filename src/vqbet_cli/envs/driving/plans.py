"""Open-loop plan scores, as the driving papers report them: a plan made from a logged
scene is compared with what the logged car then did.

The log is the expert driving held-out scenes (`record_scenes`): every step's observation,
the expert's own plan, the ego's pose and every other car's box. A plan made at step t is
scored where the log goes on for the plan's 3 s:

- L2 at 1, 2 and 3 s: the distance from the plan's waypoint that far ahead to where the
  logged ego was then; and their mean (the "average L2" of GPT-Driver's tables);
- collisions at 1, 2 and 3 s: whether the planned ego box at that waypoint (heading along
  the plan) overlaps any other car's logged box at that moment; and their mean.

`mission_following` measures whether plans follow the mission token: before the ego has
entered the junction, with a turn ahead in the log, the mission is swapped (left and right)
and the plan's lateral end point must change side.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vqbet_cli.envs.driving import tokens
from vqbet_cli.envs.driving.geometry import CAR_LENGTH, CAR_WIDTH, boxes_overlap, path_headings
from vqbet_cli.envs.driving.tokens import PLAN_DT, PLAN_STEPS

HORIZONS_S = (1.0, 2.0, 3.0)
TURN_METRES = 2.0  # a plan turns when its end point is this far to one side


@dataclass
class Scenes:
    """Logged samples of the expert's drives: one row per step whose future is logged."""

    obs: np.ndarray  # (N, OBS_DIM)
    expert_plans: np.ndarray  # (N, ACTION_DIM)
    future: np.ndarray  # (N, PLAN_STEPS, 2): the ego's logged positions, ego frame at t
    poses: np.ndarray  # (N, 3): the ego's x, y, heading at t
    # Per row, per waypoint: the other cars' boxes (K, 5: x, y, heading, length, width).
    agents: list[list[np.ndarray]] = field(default_factory=list)
    entered: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    seeds: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.obs)


def record_scenes(
    seeds: Sequence[int], progress: Callable[[int, int], None] | None = None
) -> Scenes:
    """Drive each seed's scene with the (noise-free) expert and keep every step with 3 s of
    log after it."""
    from vqbet_cli.envs.driving.env import START_LANE, DrivingEnv

    env = DrivingEnv()
    rows: dict[str, list[Any]] = {k: [] for k in ("obs", "plan", "future", "pose", "agents")}
    entered, row_seeds = [], []
    for done, seed in enumerate(seeds, start=1):
        obs, _ = env.reset(seed=int(seed))
        steps: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]] = []
        while True:
            plan = env.expert_plan()
            ego = env.ego
            pose = np.array([*ego.position, ego.heading], dtype=np.float64)
            inside = tuple(ego.lane_index[:2]) != START_LANE[:2]
            steps.append((obs, plan, pose, env.agent_boxes(), inside))
            obs, _, terminated, truncated, _ = env.step(plan)
            if terminated or truncated:
                break
        poses = np.stack([s[2] for s in steps])
        for t in range(len(steps) - PLAN_STEPS):
            obs_t, plan_t, pose_t, _, inside = steps[t]
            ahead = poses[t + 1 : t + 1 + PLAN_STEPS, :2]
            rows["obs"].append(obs_t)
            rows["plan"].append(plan_t)
            rows["future"].append(tokens.to_ego(ahead, pose_t[:2], pose_t[2]))
            rows["pose"].append(pose_t)
            rows["agents"].append([steps[t + k][3] for k in range(1, PLAN_STEPS + 1)])
            entered.append(inside)
            row_seeds.append(int(seed))
        if progress:
            progress(done, len(seeds))
    env.close()
    return Scenes(
        obs=np.asarray(rows["obs"], dtype=np.float32).reshape(-1, tokens.OBS_DIM),
        expert_plans=np.asarray(rows["plan"], dtype=np.float32).reshape(-1, tokens.ACTION_DIM),
        future=np.asarray(rows["future"]).reshape(-1, PLAN_STEPS, 2),
        poses=np.asarray(rows["pose"]).reshape(-1, 3),
        agents=rows["agents"],
        entered=np.asarray(entered, dtype=bool),
        seeds=np.asarray(row_seeds, dtype=np.int64),
    )


def _waypoint(seconds: float) -> int:
    return int(round(seconds / PLAN_DT)) - 1


def collisions(plans: np.ndarray, scenes: Scenes) -> np.ndarray:
    """(N, PLAN_STEPS) bool: whether each planned waypoint's ego box overlaps a logged car."""
    points = tokens.plan_points(np.asarray(plans, dtype=np.float64))
    hits = np.zeros(points.shape[:2], dtype=bool)
    for i in range(len(points)):
        x, y, heading = scenes.poses[i]
        world = tokens.to_world(points[i], np.array([x, y]), heading)
        headings = path_headings(np.vstack([[x, y], world]), heading)[1:]
        for k in range(PLAN_STEPS):
            boxes = scenes.agents[i][k]
            if not len(boxes):
                continue
            n = len(boxes)
            hits[i, k] = bool(
                boxes_overlap(
                    np.repeat(world[k][None], n, axis=0),
                    np.full(n, headings[k]),
                    boxes[:, :2],
                    boxes[:, 2],
                    CAR_LENGTH,
                    CAR_WIDTH,
                ).any()
            )
    return hits


def score_plans(plans: np.ndarray, scenes: Scenes) -> dict[str, float]:
    """L2 (metres) and collision rate (share of samples) at 1, 2 and 3 s, and their means."""
    points = tokens.plan_points(np.asarray(plans, dtype=np.float64))
    if points.shape != scenes.future.shape:
        raise ValueError(f"plans of shape {points.shape} for {len(scenes)} logged samples")
    errors = np.linalg.norm(points - scenes.future, axis=-1)  # (N, PLAN_STEPS)
    hits = collisions(plans, scenes)
    scores: dict[str, float] = {"samples": float(len(scenes))}
    for seconds in HORIZONS_S:
        k = _waypoint(seconds)
        scores[f"l2_{seconds:g}s"] = float(errors[:, k].mean())
        scores[f"collision_{seconds:g}s"] = float(hits[:, k].mean())
    scores["l2_mean"] = float(np.mean([scores[f"l2_{s:g}s"] for s in HORIZONS_S]))
    scores["collision_mean"] = float(np.mean([scores[f"collision_{s:g}s"] for s in HORIZONS_S]))
    return scores


def plan_side(plans: np.ndarray) -> np.ndarray:
    """-1, 0 or 1 for each plan: its last waypoint's y below -TURN_METRES, within it, or
    above it (which side is the driver's left depends on the map's handedness)."""
    last_y = tokens.plan_points(np.asarray(plans))[..., -1, 1]
    return np.where(last_y > TURN_METRES, 1, np.where(last_y < -TURN_METRES, -1, 0))


def logged_side(scenes: Scenes) -> np.ndarray:
    """The side (as `plan_side`) of each sample's logged future."""
    return plan_side(scenes.future.reshape(len(scenes), -1))


def turning_samples(scenes: Scenes) -> np.ndarray:
    """Indices of the samples taken before the junction whose logged future turns."""
    return np.flatnonzero((logged_side(scenes) != 0) & ~scenes.entered)


def mission_following(plan: Callable[[np.ndarray], np.ndarray], scenes: Scenes) -> dict[str, Any]:
    """Over the turning samples before the junction: the share whose plan turns the logged
    way, and the share whose plan turns the other way when the mission is swapped (left for
    right and right for left). `plan(obs (M, OBS_DIM)) -> plans (M, ACTION_DIM)`."""
    rows = turning_samples(scenes)
    turns = tokens.mission_of(scenes.obs[rows]) != tokens.mission_index("straight")
    rows = rows[turns]
    if not len(rows):
        return {"samples": 0}
    obs = scenes.obs[rows]
    wanted = logged_side(scenes)[rows]
    left = tokens.mission_index("left")
    swapped = np.where(tokens.mission_of(obs) == left, tokens.mission_index("right"), left)
    return {
        "turning_samples": int(len(rows)),
        "follows_mission": float(np.mean(plan_side(plan(obs)) == wanted)),
        "turns_other_way_when_swapped": float(
            np.mean(plan_side(plan(tokens.with_mission(obs, swapped))) == -wanted)
        ),
    }
