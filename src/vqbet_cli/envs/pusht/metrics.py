"""PushT's own metrics (final and peak coverage) and outcome labels (the way the T turned)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.stats import mean_interval


def pusht_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """Final and max coverage of the T block on its goal (mean and 95% interval)."""
    final = np.array([e.final_info.get("coverage", 0.0) for e in episodes], dtype=np.float64)
    peak = np.array([e.peak.get("coverage", 0.0) for e in episodes], dtype=np.float64)
    return {"final_coverage": mean_interval(final), "max_coverage": mean_interval(peak)}


# PushT: below this net turn of the T (rad) an episode counts as "no turn".
PUSHT_MIN_TURN = 0.1


def turn_label(rotation: float) -> str:
    """The direction the T was turned in, from its net rotation (rad, counter-clockwise +)."""
    if abs(rotation) < PUSHT_MIN_TURN:
        return "no turn"
    return "counter-clockwise" if rotation > 0 else "clockwise"


def pusht_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A PushT rollout's label: which way it turned the T, for episodes that succeeded."""
    if not final_info.get("is_success", False):
        return None
    return turn_label(float(final_info.get("block_rotation", 0.0)))


def pusht_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A recorded PushT demo's label, from the block angle of its states (column 4)."""
    if "state" not in arrays:
        return None
    angle = np.unwrap(np.asarray(arrays["state"], dtype=np.float64)[:, 4])
    return turn_label(float(angle[-1] - angle[0]))
