"""Vision encoders for camera observations, trained end to end from scratch.

`EncoderConfig` picks the network (`compact` for CPUs, `resnet18` for GPUs), the crop and
whether cameras share one network; `ImageEncoder` turns {camera: uint8 images} into
features for the policy.
"""

from __future__ import annotations

import importlib
from typing import Any

from vqbet_cli.models.vision.config import (
    ENCODER_KINDS,
    EncoderConfig,
    EncoderConfigError,
    EncoderWeightsError,
    ImageError,
)

# The networks load torch: imported on first use, so that reading a run config (which
# holds an EncoderConfig) stays free of it.
_LAZY = {
    "ImageEncoder": "vqbet_cli.models.vision.encoder",
    "CompactCNN": "vqbet_cli.models.vision.networks",
    "ResNet18GN": "vqbet_cli.models.vision.networks",
    "SpatialSoftmax": "vqbet_cli.models.vision.networks",
    "build_network": "vqbet_cli.models.vision.networks",
    "count_parameters": "vqbet_cli.models.vision.networks",
    "spatial_expectation": "vqbet_cli.models.vision.networks",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ENCODER_KINDS",
    "CompactCNN",
    "EncoderConfig",
    "EncoderConfigError",
    "EncoderWeightsError",
    "ImageEncoder",
    "ImageError",
    "ResNet18GN",
    "SpatialSoftmax",
    "build_network",
    "count_parameters",
    "spatial_expectation",
]
