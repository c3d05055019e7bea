"""The torch device a user names (`--device cpu|cuda|mps|auto`), checked to exist."""

from __future__ import annotations

import torch

from vqbet_cli.errors import UsageError


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UsageError("--device cuda: no CUDA device is available on this machine")
    if name == "mps" and not (
        getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()
    ):
        raise UsageError("--device mps: no MPS device is available on this machine")
    if name not in ("cpu", "cuda", "mps"):
        raise UsageError(f"unknown device '{name}' (cpu, cuda, mps or auto)")
    return torch.device(name)
