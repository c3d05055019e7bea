"""Policies over named observation parts: cameras and state vectors in, one feature vector
per step out, read by the method's model (VQ-BeT or a baseline) as its observation.

`ObservationEncoder` turns each step's parts into features: every camera's uint8 images
through the image encoder, the state parts standardised, concatenated. `EncodedModel` puts
it in front of a method's model and trains both end to end. At inference `Policy` encodes
each new step once and keeps the window's features (see `Policy.act_batch`), so a step
costs one encoder pass per camera plus the method's model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from vqbet_cli.config import ObservationConfig
from vqbet_cli.models.normalize import Normalizer
from vqbet_cli.models.vision import ImageEncoder, ImageError
from vqbet_cli.models.wrapped import WrappedMethod


@dataclass
class FrameWindows:
    """A training batch's observation windows, with each distinct frame held once.

    `frames`: {camera: (U, H, W, 3) uint8}, the distinct steps of the batch; `index`: (B, h)
    the row of `frames` at each window position (windows overlap and repeat their first
    step at an episode's start); `state`: (B, h, S) the state parts, float32."""

    frames: dict[str, torch.Tensor]
    index: torch.Tensor
    state: torch.Tensor


class ObservationEncoder(nn.Module):
    """One step's named parts -> features (N, F): cameras' features, then the state."""

    def __init__(self, config: ObservationConfig, state_dim: int) -> None:
        super().__init__()
        self.config = config
        self.cameras = tuple(config.cameras)
        self.state_keys = tuple(config.state)
        self.state_dim = int(state_dim)
        self.images = ImageEncoder(config.encoder, self.cameras)
        self.state_normalizer = Normalizer(self.state_dim)

    @property
    def output_dim(self) -> int:
        return self.images.output_dim + self.state_dim

    def forward(
        self,
        frames: Mapping[str, torch.Tensor],
        state: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Features (N, F) of frames {camera: (N, H, W, 3) uint8} and state (N, S)."""
        features = self.images(frames, generator)
        state = self.state_normalizer(state.to(features.device, features.dtype))
        return torch.cat([features, state], dim=-1)

    def split(self, obs: Mapping[str, Any], rows: int) -> tuple[dict[str, Any], np.ndarray]:
        """An environment's observation of `rows` rows ({part: (rows, ...)}) as the camera
        frames and the state (rows, S) float32, refusing a missing part or a wrong shape
        in one line (the cameras' sizes and dtypes are checked by the image encoder)."""
        if not isinstance(obs, Mapping):
            raise ImageError(
                f"the policy takes named observation parts ({', '.join(self.part_names)}); "
                f"got {type(obs).__name__}"
            )
        missing = [name for name in self.part_names if name not in obs]
        if missing:
            raise ImageError(
                f"observation part(s) {', '.join(missing)} missing "
                f"(it has: {', '.join(sorted(map(str, obs))) or 'none'})"
            )
        frames = {camera: obs[camera] for camera in self.cameras}
        for camera, batch in frames.items():
            if len(np.shape(batch)) != 4 or np.shape(batch)[0] != rows:
                raise ImageError(
                    f"camera '{camera}': expected {rows} image(s) (H, W, 3) per call, got "
                    f"shape {tuple(np.shape(batch))}"
                )
        state = np.zeros((rows, 0), dtype=np.float32)
        if self.state_keys:
            parts = [np.asarray(obs[key], dtype=np.float32) for key in self.state_keys]
            short = [k for k, v in zip(self.state_keys, parts, strict=True) if len(v) != rows]
            if any(v.ndim == 0 for v in parts) or short:
                raise ImageError(
                    f"state part(s) {', '.join(short or self.state_keys)}: expected {rows} "
                    "row(s) per call"
                )
            state = np.concatenate([v.reshape(rows, -1) for v in parts], axis=1)
        if state.shape[1] != self.state_dim:
            raise ImageError(
                f"state part(s) {', '.join(self.state_keys)} hold {state.shape[1]} numbers, "
                f"the policy was trained on {self.state_dim}"
            )
        if not np.isfinite(state).all():
            raise ImageError(f"state part(s) {', '.join(self.state_keys)} hold NaN or inf")
        return frames, state

    @property
    def part_names(self) -> tuple[str, ...]:
        return self.cameras + self.state_keys


class EncodedModel(WrappedMethod):
    """A method's model behind an `ObservationEncoder`; the model reads the features as
    its observation (its own observation normaliser is the identity: the encoder's state
    normaliser and the image features set the scale)."""

    def __init__(self, encoder: ObservationEncoder, model: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.model = model

    # The policy-model interface (see `Policy`), the inner model's.
    @property
    def obs_dim(self) -> int:
        return int(self.model.obs_dim)

    def inference_modules(self) -> list[nn.Module]:
        return self.model.inference_modules()

    def window_features(self, windows: FrameWindows) -> torch.Tensor:
        """Features (B, h, F) of a batch's windows, each distinct frame encoded once."""
        images = self.encoder.images(windows.frames)  # (U, cameras * feature_dim)
        state = self.encoder.state_normalizer(windows.state.to(images.dtype))
        return torch.cat([images[windows.index], state], dim=-1)

    def loss(
        self, windows: FrameWindows, chunks: torch.Tensor, **fixed: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, float]]:
        return self.model.loss(self.window_features(windows), chunks, **fixed)


def identity_normalizer(model: nn.Module) -> None:
    """Set a model's observation normaliser to the identity (features come pre-scaled)."""
    norm = model.obs_normalizer
    with torch.no_grad():
        norm.mean.zero_()
        norm.std.fill_(1.0)
