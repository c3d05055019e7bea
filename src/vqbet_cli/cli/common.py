"""What every command module shares: consoles, progress bars, JSON output, option help."""

from __future__ import annotations

import json
import sys
from typing import Any

from vqbet_cli.console import err, out, progress_bar

__all__ = ["err", "out", "print_json", "progress_bar", "require_at_least"]


def require_at_least(minimum: int, **options: int | None) -> None:
    """Refuse an integer option below `minimum` in the option's own name (None: not given).

    Seeds reach numpy and gymnasium, which reject negatives deep inside a run; thread counts
    reach torch, which does the same for 0.
    """
    from vqbet_cli.errors import UsageError

    for name, value in options.items():
        if value is not None and value < minimum:
            raise UsageError(f"--{name.replace('_', '-')} must be >= {minimum}")


def print_json(payload: Any) -> None:
    """Machine-readable output: one JSON document on stdout."""
    sys.stdout.write(json.dumps(payload, indent=2, default=_json_default) + "\n")


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "__fspath__"):
        return str(value)
    raise TypeError(f"cannot serialise {type(value).__name__}")


# models.policy.DEFAULT_INFERENCE_DTYPE and _BACKEND, named here so that options need not
# import torch.
DEFAULT_DTYPE = "float32"
DTYPE_HELP = (
    "Inference dtype: float32, or float64 (slower; actions independent of the batch they"
    " share, so batched and one-at-a-time evaluation agree to the last bit)."
)
DEFAULT_BACKEND = "auto"
BACKEND_HELP = (
    "Where the sampling graph runs: torch (TorchScript), onnxruntime (the extra `onnx`), or"
    " auto: onnxruntime for one environment in float32 on the CPU where installed, else torch."
)
MASK_HELP = "Sample only code combinations the training data used (VQ-BeT; default: the policy's)."
GOALS_HELP = (
    "A goal-conditioned policy's commanded goals, one per episode seed: 'random' (from the"
    " training data's held-out episodes) or a goals file (docs/goals.md)."
)
GOAL_DATA_HELP = "The store --goals random draws from (default: the training data)."


def check_goal_options(goals: str | None, goal_data: Any) -> None:
    """--goal-data belongs to --goals random."""
    from vqbet_cli.errors import UsageError

    if goal_data is not None and goals != "random":
        raise UsageError("--goal-data takes --goals random")
