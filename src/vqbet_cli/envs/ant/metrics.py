"""Multimodal Ant's own metrics (goals reached of 4, p1..p4, the entropy of the order) and
outcome labels (the order of the four goals)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.stats import entropy_bits, mean_interval, proportion_interval


def ant_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """Goals reached per episode (of 4, the paper's score) with its interval; p1..p4, the
    share of episodes that reached at least k goals; the orders of the episodes that
    reached all four with their entropy (log2 24 = 4.58 bits when every order is equally
    common); which goal was reached first; and the share of episodes that ended upright."""
    from vqbet_cli.envs.ant.env import N_GOALS, ORDERS, mode_name

    reached = np.array([int(e.final_info.get("n_reached", 0)) for e in episodes], np.float64)
    n = len(episodes)
    metrics: dict[str, Any] = {"goals_mean": mean_interval(reached)}
    for k in range(1, N_GOALS + 1):
        metrics[f"p{k}"] = proportion_interval(int((reached >= k).sum()), n)
    orders = [0] * len(ORDERS)
    first = [0] * N_GOALS
    for e in episodes:
        mode = int(e.final_info.get("mode", -1))
        if 0 <= mode < len(ORDERS):
            orders[mode] += 1
        visited = list(e.final_info.get("reached", []))
        if visited:
            first[int(visited[0])] += 1
    metrics["order_counts"] = {mode_name(m): c for m, c in enumerate(orders) if c}
    metrics["orders_seen"] = sum(c > 0 for c in orders)
    metrics["order_entropy_bits"] = entropy_bits(orders)
    metrics["first_goal_counts"] = first
    upright = sum(bool(e.final_info.get("upright", True)) for e in episodes)
    metrics["upright_rate"] = proportion_interval(upright, n)
    if episodes and all("commanded_reached" in e.final_info for e in episodes):
        # Commanded corners (goals.py): corners reached in the commanded order (of the
        # command's length, 2 as the paper's) and the share that reached all of them.
        ordered = np.array([int(e.final_info["commanded_reached"]) for e in episodes], np.float64)
        metrics["goal_goals_mean"] = mean_interval(ordered)
        won = sum(bool(e.final_info.get("commanded_success")) for e in episodes)
        metrics["goal_success_rate"] = proportion_interval(won, n)
    return metrics


def ant_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A rollout's label: the order of its four goals, once all four are reached."""
    from vqbet_cli.envs.ant.env import mode_name

    mode = int(final_info.get("mode", -1))
    return mode_name(mode) if mode >= 0 else None


def ant_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A collected demo's label: the order the environment saw (`meta/env_mode`)."""
    from vqbet_cli.envs.ant.env import ORDERS, mode_name

    mode = int(meta.get("env_mode", -1)) if "env_mode" in meta else -1
    return mode_name(mode) if 0 <= mode < len(ORDERS) else None
