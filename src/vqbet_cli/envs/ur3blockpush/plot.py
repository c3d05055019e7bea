"""UR3 BlockPush's plot scene: the goal circles, each episode's block and effector paths."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vqbet_cli.envs.scene import scene_axes, scene_observations

GOAL_COLORS = ("#d94040", "#4073d9")


def draw_ur3(ax: Any, episodes: Sequence[Any], colors: dict[str | None, str]) -> str:
    """The table seen from above under the episodes' paths, for `vqbet eval`'s plots; the
    panel title."""
    from matplotlib.patches import Circle

    from vqbet_cli.envs.ur3blockpush.env import GOAL_RADIUS, GOALS, OBS_DIM, WORKSPACE

    for goal, color in zip(GOALS, GOAL_COLORS, strict=True):
        ax.add_patch(Circle(goal, GOAL_RADIUS, facecolor=color, alpha=0.3, edgecolor="none"))
    for episode in episodes:
        obs = scene_observations(episode, OBS_DIM, "ur3blockpush")
        color = colors[episode.outcome]
        for k in range(2):
            block = obs[:, 2 + 2 * k : 4 + 2 * k]
            ax.plot(block[:, 0], block[:, 1], color=color, linewidth=0.7, linestyle="--")
            ax.plot(*block[0], marker="s", markersize=3, color=color, fillstyle="none")
        ax.plot(obs[:, 0], obs[:, 1], color=color, linewidth=1.1, alpha=0.8)
    (x0, x1), (y0, y1) = WORKSPACE
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    scene_axes(ax)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return "UR3 BlockPush"
