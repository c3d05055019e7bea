"""Constructor and `reset(options=...)` arguments every environment checks the same way."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np


def start_state(options: dict[str, Any] | None, size: int) -> np.ndarray | None:
    """`options["state"]` as `size` finite float64 numbers, or None when not given."""
    return vector_option(options, "state", size)


def reset_state(
    options: dict[str, Any] | None,
    size: int,
    seed: int | None,
    np_random: np.random.Generator,
    sample: Callable[[np.random.Generator], np.ndarray],
) -> np.ndarray:
    """The state a reset starts from: `options["state"]` when given, else `sample` of a
    fresh generator of `seed` (so a scene is a function of its seed alone), or of the
    environment's own `np_random` when there is no seed."""
    state = start_state(options, size)
    if state is None:
        state = sample(np.random.default_rng(seed) if seed is not None else np_random)
    return state


def vector_option(options: dict[str, Any] | None, name: str, size: int) -> np.ndarray | None:
    """`options[name]` as `size` finite float64 numbers, or None when not given."""
    if not options or name not in options:
        return None
    try:
        value = np.asarray(options[name], dtype=np.float64)
    except (TypeError, ValueError):
        value = np.zeros(0)
    if value.shape != (size,) or not np.all(np.isfinite(value)):
        raise ValueError(f"options[{name!r}] must be {size} finite numbers")
    return value


def checked_action(action: Any, size: int, what: str) -> np.ndarray:
    """`action` as `size` float64 numbers; a ValueError naming `what` an action is (e.g. "a
    BlockPush action is 2 finite numbers (dx, dy in metres)") for any other shape or for
    NaN and infinities."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (size,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what}, got shape {a.shape}")
    return a


def checked_render_mode(render_mode: str | None) -> str | None:
    """None or "rgb_array", the render modes the environments support."""
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
    return render_mode


def headless_mujoco() -> None:
    """Let MuJoCo render through EGL on a machine without a display, unless the user chose
    a backend. MuJoCo reads the choice when it is imported: call this before that."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")
