"""UR3 BlockPush's own metrics (blocks placed of 2, p1, p2, the order's entropy) and outcome
labels (which block went first)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.stats import entropy_bits, mean_interval, proportion_interval


def ur3_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """Blocks placed per episode (of 2, the paper's score) with its interval; p1 (at least
    one placed) and p2 (both); and which block the completed rollouts pushed first, with
    the entropy of that choice (1 bit when both orders are equally common)."""
    from vqbet_cli.envs.ur3blockpush.env import N_MODES

    placed = np.array([int(e.final_info.get("n_placed", 0)) for e in episodes], np.float64)
    counts = [0] * N_MODES
    for e, n in zip(episodes, placed, strict=True):
        mode = int(e.final_info.get("mode", -1))
        if n == 2 and 0 <= mode < N_MODES:
            counts[mode] += 1
    n = len(episodes)
    metrics = {
        "blocks_mean": mean_interval(placed),
        "p1": proportion_interval(int((placed >= 1).sum()), n),
        "p2": proportion_interval(int((placed >= 2).sum()), n),
        "mode_counts": counts,
        "mode_entropy_bits": entropy_bits(counts),
    }
    if episodes and all("commanded_placed" in e.final_info for e in episodes):
        # A commanded order (goals.py): blocks placed in that order, of 2, and the share of
        # episodes that placed both in it.
        ordered = np.array([int(e.final_info["commanded_placed"]) for e in episodes], np.float64)
        metrics["goal_blocks_mean"] = mean_interval(ordered)
        metrics["goal_success_rate"] = proportion_interval(int((ordered >= 2).sum()), n)
    return metrics


def ur3_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A rollout's label: which block went first, once both are placed."""
    from vqbet_cli.envs.ur3blockpush.env import mode_name

    if int(final_info.get("n_placed", 0)) < 2:
        return None
    return mode_name(int(final_info.get("mode", -1)))


def ur3_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A collected demo's label: the order the environment saw (`meta/env_mode`)."""
    from vqbet_cli.envs.ur3blockpush.env import N_MODES, mode_name

    mode = int(meta.get("env_mode", -1)) if "env_mode" in meta else -1
    return mode_name(mode) if 0 <= mode < N_MODES else None
