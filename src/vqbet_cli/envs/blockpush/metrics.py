"""BlockPush's own metrics (p1, p2, the order's entropy) and outcome labels (its order)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.stats import entropy_bits, proportion_interval


def blockpush_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """p1 (at least one block placed), p2 (both), and which of the 4 orders the completed
    rollouts took, with its entropy (2 bits when all 4 are equally common)."""
    from vqbet_cli.envs.blockpush.env import N_MODES

    placed = [int(e.final_info.get("n_placed", 0)) for e in episodes]
    counts = [0] * N_MODES
    for e, n in zip(episodes, placed, strict=True):
        mode = int(e.final_info.get("mode", -1))
        if n == 2 and 0 <= mode < N_MODES:
            counts[mode] += 1
    n = len(episodes)
    metrics = {
        "p1": proportion_interval(sum(p >= 1 for p in placed), n),
        "p2": proportion_interval(sum(p >= 2 for p in placed), n),
        "mode_counts": counts,
        "mode_entropy_bits": entropy_bits(counts),
    }
    if episodes and all("commanded_success" in e.final_info for e in episodes):
        # A commanded assignment (goals.py): both blocks in their commanded targets.
        hits = sum(bool(e.final_info["commanded_success"]) for e in episodes)
        metrics["goal_success_rate"] = proportion_interval(hits, n)
    return metrics


def blockpush_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A BlockPush rollout's label: its order, once both blocks are placed."""
    from vqbet_cli.envs.blockpush.env import mode_name

    if int(final_info.get("n_placed", 0)) < 2:
        return None
    return mode_name(int(final_info.get("mode", -1)))


def blockpush_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A collected BlockPush demo's label: the mode stored with it (`meta/mode`)."""
    from vqbet_cli.envs.blockpush.env import N_MODES, mode_name

    if "mode" not in meta:
        return None
    mode = int(meta["mode"])
    return mode_name(mode) if 0 <= mode < N_MODES else None
