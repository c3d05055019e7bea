"""The driving task's closed-loop metrics (mission success, crashes, time to complete) and
outcome labels (the exit taken)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.stats import entropy_bits, mean_interval, proportion_interval


def driving_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """Mission success (left by the commanded exit without a crash) with its interval;
    crash and off-road rates; wrong exits; the time to complete of the successful episodes;
    the exits taken and their entropy."""
    from vqbet_cli.envs.driving.tokens import MISSIONS

    infos = [e.final_info for e in episodes]
    n = len(infos)
    won = sum(bool(i.get("is_success")) for i in infos)
    metrics: dict[str, Any] = {
        "success_rate": proportion_interval(won, n),
        "crash_rate": proportion_interval(sum(bool(i.get("crashed")) for i in infos), n),
        "off_road_rate": proportion_interval(sum(bool(i.get("off_road")) for i in infos), n),
        "wrong_exit_rate": proportion_interval(
            sum(int(i.get("mode", -1)) >= 0 and not i.get("is_success") for i in infos), n
        ),
    }
    times = np.array([float(i["time_s"]) for i in infos if i.get("is_success")])
    if len(times):
        metrics["time_to_complete_s"] = mean_interval(times)
    # Evaluations keep an info's numbers only: the exit taken is its `mode`.
    exits = [sum(int(i.get("mode", -1)) == m for i in infos) for m in range(len(MISSIONS))]
    metrics["exit_counts"] = dict(zip(MISSIONS, exits, strict=True))
    metrics["exit_entropy_bits"] = entropy_bits(exits)
    return metrics


def driving_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A rollout's label: the exit it left by (left, straight or right)."""
    from vqbet_cli.envs.driving.tokens import MISSIONS

    mode = int(final_info.get("mode", -1))
    return MISSIONS[mode] if 0 <= mode < len(MISSIONS) else None


def driving_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A collected demo's label: the exit the environment saw it take (`meta/env_mode`)."""
    from vqbet_cli.envs.driving.tokens import MISSIONS

    mode = int(meta.get("env_mode", -1)) if "env_mode" in meta else -1
    return MISSIONS[mode] if 0 <= mode < len(MISSIONS) else None
