"""vqbet: behaviour generation with latent actions (VQ-BeT)."""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["__version__", "load_policy"]


def load_policy(
    path_or_zoo_name: Any,
    device: str = "cpu",
    sampling: Any = None,
    checkpoint: int | str | None = None,
    dtype: str = "float32",
    backend: str = "auto",
) -> Any:
    """Load a trained policy: a run directory or `zoo:NAME`; `dtype` "float32" or "float64"
    (inference); `backend` "auto", "torch" or "onnxruntime". See docs/api.md."""
    from vqbet_cli.artifacts.loader import load_policy as _load

    return _load(
        path_or_zoo_name,
        device=device,
        sampling=sampling,
        checkpoint=checkpoint,
        dtype=dtype,
        backend=backend,
    )
