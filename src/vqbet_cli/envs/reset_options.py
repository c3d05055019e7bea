"""What every environment's `reset(options=...)` accepts beyond a seed."""

from __future__ import annotations

from typing import Any

import numpy as np


def start_state(options: dict[str, Any] | None, size: int) -> np.ndarray | None:
    """`options["state"]` as `size` finite float64 numbers, or None when not given."""
    if not options or "state" not in options:
        return None
    state = np.asarray(options["state"], dtype=np.float64)
    if state.shape != (size,) or not np.all(np.isfinite(state)):
        raise ValueError(f"options['state'] must be {size} finite numbers")
    return state
