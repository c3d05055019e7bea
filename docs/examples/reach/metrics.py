"""Reach's own metrics (which goal the successful episodes reached) and outcome labels."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from vqbet_cli.stats import entropy_bits

from .env import GOAL_NAMES


def reach_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    counts = [0] * len(GOAL_NAMES)
    for episode in episodes:
        if (goal := int(episode.final_info.get("goal", -1))) >= 0:
            counts[goal] += 1
    return {"goal_counts": counts, "goal_entropy_bits": entropy_bits(counts)}


def reach_outcome(final_info: Mapping[str, Any]) -> str | None:
    goal = int(final_info.get("goal", -1))
    return GOAL_NAMES[goal] if goal >= 0 else None


def reach_data_outcome(arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> str | None:
    mode = int(meta.get("mode", -1))
    return GOAL_NAMES[mode] if 0 <= mode < len(GOAL_NAMES) else None
