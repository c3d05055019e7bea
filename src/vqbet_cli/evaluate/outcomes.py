"""What each episode ended up doing, as a label, for rollouts and for recorded demos alike.

An environment registers two functions (`EnvSpec.outcome`, `EnvSpec.data_outcome`): one
reads a finished rollout's last info, the other a stored episode. The labels are
comparable, so `vqbet eval` can put the policy's outcome distribution beside the data's.
`None` means the episode did not complete the behaviour the label describes.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from vqbet_cli.stats import entropy_bits


def outcome_summary(labels: Sequence[str | None]) -> dict[str, Any]:
    """Counts of each label of the completed episodes and the entropy of their distribution."""
    counts = Counter(label for label in labels if label is not None)
    ordered = dict(sorted(counts.items()))
    return {
        "counts": ordered,
        "completed": sum(ordered.values()),
        "episodes": len(labels),
        "entropy_bits": entropy_bits(list(ordered.values())),
    }


def matched_entropy_bits(
    labels: Sequence[str | None], size: int, draws: int = 200, seed: int = 0
) -> float | None:
    """The data's outcome entropy as `size` completed episodes would show it: the mean over
    `draws` random subsets of that size (without replacement). Entropy estimated from few
    episodes is biased low (it cannot exceed log2 of their number), so a policy's entropy
    over its completed rollouts is compared with this, not with the whole data's. None when
    `size` is 0 or exceeds the data's completed episodes."""
    completed = [label for label in labels if label is not None]
    if size < 1 or size > len(completed):
        return None
    rng = np.random.default_rng(seed)
    values = []
    for _ in range(draws):
        picked = rng.choice(len(completed), size=size, replace=False)
        counts = Counter(completed[i] for i in picked)
        values.append(entropy_bits(list(counts.values())))
    return float(np.mean(values))
