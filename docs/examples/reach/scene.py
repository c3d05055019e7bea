"""Reach's plot scene: the two goals, and each episode's path from its start."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from vqbet_cli.envs.scene import scene_axes, scene_observations

from .env import GOAL_RADIUS, GOALS


def draw_reach(ax: Any, episodes: Sequence[Any], colors: Mapping[str | None, str]) -> str:
    from matplotlib.patches import Circle

    for goal in GOALS:
        ax.add_patch(Circle(tuple(goal), GOAL_RADIUS, facecolor="#dddddd", edgecolor="none"))
    for episode in episodes:
        path = scene_observations(episode, 2, "reach")
        ax.plot(path[:, 0], path[:, 1], color=colors[episode.outcome], linewidth=1.0)
        ax.plot(*path[0], marker="o", markersize=3, color=colors[episode.outcome])
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    scene_axes(ax)
    return "Reach"
