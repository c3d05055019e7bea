"""Warnings about a VQ-BeT config (VQBeTConfig) that the training data makes risky, given
before training."""

from __future__ import annotations

import numpy as np

from vqbet_cli.data.demonstrations import Demonstrations

# Median over observation dimensions of (spread of the episodes' first observations) /
# (spread of all observations). Franka Kitchen from the scripted expert gives 0.001, the
# PushT human demos 1.4 (docs/results.md); below this, the episodes start from one state.
SHARED_START_RATIO = 0.05


def start_spread(demos: Demonstrations, episodes: np.ndarray) -> float:
    """How much the first observations of `episodes` differ, relative to all observations."""
    if len(episodes) < 2:
        return float("inf")
    first = demos.obs[demos.episode_starts[episodes]]
    # Accumulated in float64 without a float64 copy of every observation.
    overall = demos.obs.std(axis=0, dtype=np.float64)
    varying = overall > 1e-8
    if not varying.any():
        return float("inf")
    return float(np.median(first.std(axis=0, dtype=np.float64)[varying] / overall[varying]))


def shared_start_warning(
    demos: Demonstrations, episodes: np.ndarray, offset: bool, offset_codes: str
) -> str | None:
    """A warning when the offset is learnt on sampled codes and the episodes share one start
    state: the first window then cannot tell the demos' modes apart, and the sampled-code
    offset learns to move every draw to one compromise first action."""
    if not offset or offset_codes != "sampled":
        return None
    spread = start_spread(demos, episodes)
    if spread >= SHARED_START_RATIO:
        return None
    return (
        f"warning: the episodes start from one state (first-step spread {spread:.3f} of the "
        "data's); with policy.offset_codes 'sampled' every first action may collapse to one "
        'mode. Consider policy.offset_codes: "true" (see docs/kitchen.md).'
    )
