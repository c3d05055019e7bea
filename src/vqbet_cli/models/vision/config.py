"""The image encoder's settings, and the errors its checks raise."""

from __future__ import annotations

import os
from dataclasses import dataclass

from vqbet_cli.errors import ArtifactError, DataError, UsageError

ENCODER_KINDS = ("compact", "resnet18")
COMPACT_CHANNELS = (32, 64, 64, 128)
# The smallest side (after the crop) whose last feature map is at least 2x2: on a 1x1 map
# the spatial-softmax keypoints are constant and nothing before them learns. The compact
# CNN halves the side four times, the ResNet five (its stem's stride and max-pool, then
# three strided stages).
MIN_INPUT_SIDE = {"compact": 17, "resnet18": 33}


class EncoderConfigError(UsageError, ValueError):
    """An `EncoderConfig` field out of range, or camera names an encoder cannot take."""


class ImageError(DataError, ValueError):
    """Camera images the encoder cannot read: a missing camera, a wrong size, dtype or layout."""


class EncoderWeightsError(ArtifactError, ValueError):
    """A frozen-weights file whose tensors do not fit the configured encoder."""


@dataclass
class EncoderConfig:
    """How camera images become features.

    `compact` is a small CNN that trains on a 2-core CPU; `resnet18` is Diffusion Policy's
    encoder (ResNet-18 with GroupNorm and spatial-softmax keypoints), for a GPU. Both are
    trained from scratch unless `frozen_weights` names a safetensors file of the user's.
    """

    kind: str = "compact"
    feature_dim: int = 64  # features per camera
    # Side of the square random crop taken in training (a center crop in evaluation); 0
    # keeps the whole image. 84 of 96 is Diffusion Policy's PushT setting.
    crop: int = 84
    shared: bool = False  # one encoder for every camera rather than one each
    frozen_weights: str | None = None  # safetensors file of the encoder's weights, kept fixed
    image_size: tuple[int, int] = (96, 96)  # the cameras' height and width (from the data)
    # compact: the four convolutions' channels. (16, 32, 64, 64) trains about 3x faster on
    # a 2-core CPU than the default (benchmarks/performance/encoder_speed.py --channels).
    channels: tuple[int, ...] = COMPACT_CHANNELS

    def __post_init__(self) -> None:
        if self.kind not in ENCODER_KINDS:
            raise EncoderConfigError(
                f"EncoderConfig.kind must be one of {', '.join(ENCODER_KINDS)}, not {self.kind!r}"
            )
        if not _is_int(self.feature_dim) or self.feature_dim < 1:
            raise EncoderConfigError(
                f"EncoderConfig.feature_dim must be an integer >= 1, not {self.feature_dim!r}"
            )
        size = self.image_size
        if (
            not isinstance(size, tuple | list)
            or len(size) != 2
            or not all(_is_int(side) and side >= 1 for side in size)
        ):
            raise EncoderConfigError(
                f"EncoderConfig.image_size must be two integers >= 1 (height, width), not {size!r}"
            )
        self.image_size = (int(size[0]), int(size[1]))
        if not _is_int(self.crop) or self.crop < 0:
            raise EncoderConfigError(
                f"EncoderConfig.crop must be an integer >= 0 (0: no crop), not {self.crop!r}"
            )
        if self.crop > min(self.image_size):
            height, width = self.image_size
            raise EncoderConfigError(
                f"EncoderConfig.crop ({self.crop}) must not exceed the image's "
                f"{height}x{width} size"
            )
        channels = self.channels
        if (
            not isinstance(channels, tuple | list)
            or not channels
            or not all(_is_int(width) and width >= 1 for width in channels)
        ):
            raise EncoderConfigError(
                f"EncoderConfig.channels must be a list of integers >= 1, not {channels!r}"
            )
        self.channels = tuple(int(width) for width in channels)
        side = min(self.input_size)
        if side < MIN_INPUT_SIDE[self.kind]:
            raise EncoderConfigError(
                f"the {self.kind} encoder needs images of at least {MIN_INPUT_SIDE[self.kind]} "
                f"px a side after the crop, not {side} (its last feature map would be 1x1 and "
                "learn nothing)"
            )
        if not isinstance(self.shared, bool):
            raise EncoderConfigError(
                f"EncoderConfig.shared must be true or false, not {self.shared!r}"
            )
        if isinstance(self.frozen_weights, os.PathLike):
            self.frozen_weights = os.fspath(self.frozen_weights)
        if self.frozen_weights is not None and (
            not isinstance(self.frozen_weights, str) or not self.frozen_weights
        ):
            raise EncoderConfigError(
                "EncoderConfig.frozen_weights must be a path to a safetensors file or null, "
                f"not {self.frozen_weights!r}"
            )

    @property
    def input_size(self) -> tuple[int, int]:
        """Height and width of the images the network sees (after the crop)."""
        return (self.crop, self.crop) if self.crop else self.image_size


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
