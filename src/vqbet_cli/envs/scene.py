"""What every environment's plot scene shares: observations checked, axes styled, colours.

A scene draws with matplotlib on axes `vqbet eval` gives it (see `spec.PlotScene`); the
episodes are `evaluate.plots.Trajectory`, anything with an `obs` array and an `outcome`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Tick labels of a scene panel, in points (the plots' text is 8 pt).
TICK_SIZE = 6


def scene_observations(episode: Any, min_dim: int, env_name: str) -> np.ndarray:
    """An episode's observations as (T, D), refused unless D >= min_dim."""
    obs = np.asarray(episode.obs, dtype=np.float64)
    if obs.ndim == 1:
        obs = obs[:, None]
    if obs.ndim != 2 or obs.shape[1] < min_dim:
        raise ValueError(
            f"{env_name} plots need (T, >= {min_dim}) observations, got shape {obs.shape}"
        )
    return obs


def scene_axes(ax: Any) -> None:
    """Equal scales on both axes, small ticks."""
    ax.set_aspect("equal")
    ax.tick_params(labelsize=TICK_SIZE)


def rgb(color: tuple[int, int, int]) -> tuple[float, float, float]:
    """A 0-255 colour as matplotlib's 0-1 floats."""
    r, g, b = color
    return r / 255, g / 255, b / 255
