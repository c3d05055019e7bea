"""Multimodal Ant's plot scene: the four goal discs and each episode's torso path."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vqbet_cli.envs.scene import scene_axes, scene_observations


def draw_ant(ax: Any, episodes: Sequence[Any], colors: dict[str | None, str]) -> str:
    """The arena seen from above under the episodes' torso paths, for `vqbet eval`'s plots;
    the panel title."""
    from matplotlib.patches import Circle

    from vqbet_cli.envs.ant.env import GOAL_RADIUS, GOALS, OBS_DIM

    for i, goal in enumerate(GOALS):
        ax.add_patch(Circle(goal, GOAL_RADIUS, facecolor="#d94040", alpha=0.25, edgecolor="none"))
        ax.annotate(str(i), goal, ha="center", va="center", fontsize=7)
    for episode in episodes:
        obs = scene_observations(episode, OBS_DIM, "ant")
        color = colors[episode.outcome]
        ax.plot(obs[:, 0], obs[:, 1], color=color, linewidth=0.9, alpha=0.8)
        ax.plot(*obs[0, :2], marker="o", markersize=3, color=color, fillstyle="none")
    ax.set_xlim(-3, 19)
    ax.set_ylim(-3, 19)
    scene_axes(ax)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return "Multimodal Ant"
