"""Vision encoders for camera observations, trained end to end from scratch.

`EncoderConfig` picks the network (`compact` for CPUs, `resnet18` for GPUs), the crop and
whether cameras share one network; `ImageEncoder` turns {camera: uint8 images} into
features for the policy.
"""

from vqbet_cli.models.vision.config import (
    ENCODER_KINDS,
    EncoderConfig,
    EncoderConfigError,
    EncoderWeightsError,
    ImageError,
)
from vqbet_cli.models.vision.encoder import ImageEncoder
from vqbet_cli.models.vision.networks import (
    CompactCNN,
    ResNet18GN,
    SpatialSoftmax,
    build_network,
    count_parameters,
    spatial_expectation,
)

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
