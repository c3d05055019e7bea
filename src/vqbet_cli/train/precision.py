"""Mixed precision for policy training: matrix products in bfloat16 under autocast.

The weights, optimiser state and checkpoints stay float32; only the products inside the
forward pass (and their gradients) run in bfloat16, which CPUs with AVX-512 BF16 or AMX and
CUDA GPUs from Ampere on compute faster.
"""

from __future__ import annotations

import contextlib
from contextlib import AbstractContextManager

import torch

from vqbet_cli.config import PRECISIONS
from vqbet_cli.errors import UsageError


def check_precision(precision: str, device: torch.device) -> None:
    """Refuse a precision this device cannot train in, before any work starts."""
    if precision not in PRECISIONS:
        raise UsageError(f"unknown precision '{precision}' ({' or '.join(PRECISIONS)})")
    if precision == "fp32":
        return
    if device.type == "mps":
        raise UsageError("bf16 training is not available on mps yet; use --precision fp32")
    if device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise UsageError("this CUDA device has no bfloat16 support; use --precision fp32")


def autocast(precision: str, device: torch.device) -> AbstractContextManager[object]:
    """The context one training step's forward pass runs in (checked once before training
    by `check_precision`, not at every step)."""
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)
