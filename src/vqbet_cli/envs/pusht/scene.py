"""PushT's plot scene: the goal, the walls, each episode's block start and agent path."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from vqbet_cli.envs.scene import rgb, scene_axes, scene_observations


def draw_pusht(ax: Any, episodes: Sequence[Any], colors: dict[str | None, str]) -> str:
    """The pusht scene under the episodes' paths, for `vqbet eval`'s plots; the panel title."""
    from matplotlib.patches import Polygon, Rectangle

    from vqbet_cli.envs.pusht.geometry import GOAL_POSE, WALL_SEGMENTS, WORLD_SIZE, t_parts_world
    from vqbet_cli.envs.pusht.render import GOAL_COLOR, WALL_COLOR

    goal = rgb(GOAL_COLOR)
    for part in t_parts_world(GOAL_POSE):
        ax.add_patch(Polygon(part, closed=True, facecolor=goal, edgecolor="none", alpha=0.6))
    (lo, _), (hi, _) = WALL_SEGMENTS[1]
    ax.add_patch(Rectangle((lo, lo), hi - lo, hi - lo, fill=False, edgecolor=rgb(WALL_COLOR)))
    for episode in episodes:
        obs = scene_observations(episode, 20, "pusht")
        color = colors[episode.outcome]
        # The block's start outline, recovered from the first observation's keypoints.
        for part in t_parts_world(pusht_pose_from_keypoints(obs[0, :18].reshape(9, 2))):
            ax.add_patch(
                Polygon(part, closed=True, fill=False, edgecolor=color, linewidth=0.6, alpha=0.35)
            )
        agent = obs[:, 18:20]
        ax.plot(agent[:, 0], agent[:, 1], color=color, linewidth=1.0, alpha=0.75)
        ax.plot(*agent[0], marker="o", markersize=3, color=color)
    ax.set_xlim(0.0, WORLD_SIZE)
    # y points down in the env and its frames (image rows); keep plots looking the same.
    ax.set_ylim(WORLD_SIZE, 0.0)
    scene_axes(ax)
    return "PushT"


def keypoint_vectors(states: np.ndarray) -> np.ndarray:
    """Recorded states (T, 5) -> the 20-number keypoint observations the scene draws."""
    from vqbet_cli.envs.pusht.env import keypoints_from_states

    states = np.asarray(states, dtype=np.float64).reshape(-1, 5)
    keypoints = keypoints_from_states(states).reshape(len(states), -1)
    return np.concatenate([keypoints, states[:, :2]], axis=1)


def pusht_pose_from_keypoints(keypoints: np.ndarray) -> tuple[float, float, float]:
    """The block pose (x, y, angle) whose keypoints best fit `keypoints` (9, 2), least squares."""
    from vqbet_cli.envs.pusht.geometry import T_KEYPOINTS

    world = np.asarray(keypoints, dtype=np.float64).reshape(-1, 2)
    body_c = T_KEYPOINTS - T_KEYPOINTS.mean(axis=0)
    world_c = world - world.mean(axis=0)
    # The 2-D Procrustes rotation: angle of sum(body x world) over sum(body . world).
    cross = float(np.sum(body_c[:, 0] * world_c[:, 1] - body_c[:, 1] * world_c[:, 0]))
    dot = float(np.sum(body_c * world_c))
    angle = math.atan2(cross, dot)
    c, s = math.cos(angle), math.sin(angle)
    mx, my = T_KEYPOINTS.mean(axis=0)
    wx, wy = world.mean(axis=0)
    return float(wx - (c * mx - s * my)), float(wy - (s * mx + c * my)), angle
