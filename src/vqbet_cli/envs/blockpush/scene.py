"""BlockPush's plot scene: the targets, each episode's block and pusher paths."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vqbet_cli.envs.scene import rgb, scene_axes, scene_observations


def draw_blockpush(ax: Any, episodes: Sequence[Any], colors: dict[str | None, str]) -> str:
    """The blockpush scene under the episodes' paths, for `vqbet eval`'s plots; the panel title."""
    from matplotlib.patches import Circle

    from vqbet_cli.envs.blockpush.env import GOAL_DISTANCE
    from vqbet_cli.envs.blockpush.render import TARGET_COLORS, VIEW_SPAN, VIEW_X0, VIEW_Y1

    # Targets first, all of them, so no episode's path is hidden under another's zone.
    for episode in episodes:
        first = scene_observations(episode, 16, "blockpush")[0]
        for k in range(2):
            centre = (first[6 + 3 * k], first[7 + 3 * k])
            ax.add_patch(
                Circle(centre, GOAL_DISTANCE, facecolor=rgb(TARGET_COLORS[k]), edgecolor="none")
            )
    for episode in episodes:
        obs = scene_observations(episode, 16, "blockpush")
        color = colors[episode.outcome]
        for k in range(2):
            block = obs[:, 3 * k : 3 * k + 2]
            ax.plot(block[:, 0], block[:, 1], color=color, linewidth=0.7, linestyle="--")
            ax.plot(*block[0], marker="s", markersize=3, color=color, fillstyle="none")
        pusher = obs[:, 12:14]
        ax.plot(pusher[:, 0], pusher[:, 1], color=color, linewidth=1.1, alpha=0.8)
    # The renderer's view: x to the right, y up.
    ax.set_xlim(VIEW_X0, VIEW_X0 + VIEW_SPAN)
    ax.set_ylim(VIEW_Y1 - VIEW_SPAN, VIEW_Y1)
    scene_axes(ax)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return "BlockPush"
