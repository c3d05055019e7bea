"""What each episode ended up doing, as a label, for rollouts and for recorded demos alike.

An environment registers two functions (`EnvSpec.outcome`, `EnvSpec.data_outcome`): one
reads a finished rollout's last info, the other a stored episode. The labels are
comparable, so `vqbet eval` can put the policy's outcome distribution beside the data's.
`None` means the episode did not complete the behaviour the label describes.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.evaluate.metrics import entropy_bits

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


def blockpush_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A BlockPush rollout's label: its order, once both blocks are placed."""
    from vqbet_cli.envs.blockpush import mode_name

    if int(final_info.get("n_placed", 0)) < 2:
        return None
    return mode_name(int(final_info.get("mode", -1)))


def blockpush_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A collected BlockPush demo's label: the mode stored with it (`meta/mode`)."""
    from vqbet_cli.envs.blockpush import N_MODES, mode_name

    if "mode" not in meta:
        return None
    mode = int(meta["mode"])
    return mode_name(mode) if 0 <= mode < N_MODES else None


def kitchen_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A Kitchen rollout's label: the order of its 4 tasks, once all 4 are done."""
    from vqbet_cli.envs.kitchen import mode_name

    mode = int(final_info.get("mode", -1))
    return mode_name(mode) if mode >= 0 else None


def kitchen_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A collected Kitchen demo's label: the order the environment saw (`meta/env_mode`)."""
    from vqbet_cli.envs.kitchen import ORDERS, mode_name

    mode = int(meta.get("env_mode", -1)) if "env_mode" in meta else -1
    return mode_name(mode) if 0 <= mode < len(ORDERS) else None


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
