"""Camera images to features: checks, crops, one network per camera or one shared."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from vqbet_cli.models.compiled import compile_for_inference
from vqbet_cli.models.vision.config import (
    EncoderConfig,
    EncoderConfigError,
    EncoderWeightsError,
    ImageError,
)
from vqbet_cli.models.vision.networks import build_network

SHARED = "shared"  # the key of the one network in `ImageEncoder.networks` when shared


class ImageEncoder(nn.Module):
    """Features of every camera's images, concatenated in `camera_names` order.

    Takes {camera: uint8 tensor (B, H, W, 3) or (B, T, H, W, 3)} and returns float features
    (B, [T,] len(camera_names) * feature_dim). In training mode each image (each step of
    each sample) gets its own random crop; in evaluation mode the center crop of the same
    size, so the two see images of one shape. Keys other than the cameras are ignored.
    """

    def __init__(self, config: EncoderConfig, camera_names: Sequence[str]) -> None:
        super().__init__()
        names = list(camera_names)
        if not names:
            raise EncoderConfigError("an image encoder needs at least one camera name")
        for name in names:
            if not isinstance(name, str) or not name or "." in name:
                raise EncoderConfigError(
                    f"camera name {name!r} must be a non-empty string without '.'"
                )
        if len(set(names)) != len(names):
            raise EncoderConfigError(f"camera names repeat: {names}")
        self.config = config
        self.camera_names = tuple(names)
        keys = [SHARED] if config.shared else names
        self.networks = nn.ModuleDict(
            {key: build_network(config.kind, config.feature_dim, config.channels) for key in keys}
        )
        self.frozen = False
        # Traced copies of the networks for evaluation mode (`trace_networks`); a plain dict,
        # so they are not submodules and never enter a state_dict.
        self._graphs: dict[str, torch.jit.ScriptModule] = {}
        if config.frozen_weights is not None:
            self.load_frozen(config.frozen_weights)

    @property
    def output_dim(self) -> int:
        return len(self.camera_names) * self.config.feature_dim

    def network(self, camera: str) -> nn.Module:
        return self.networks[SHARED if self.config.shared else camera]

    def train(self, mode: bool = True) -> ImageEncoder:
        super().train(mode)
        if mode:
            self._graphs = {}  # their weights are about to change
        if self.frozen:
            self.networks.eval()
        return self

    def trace_networks(self) -> bool:
        """Trace each network, frozen at its current weights, into a graph that `forward`
        uses from now on in evaluation mode: the same features with less per-layer Python
        cost, which matters at batch 1 (a robot's step). Switching to training mode drops
        the graphs. False, and the eager networks serve, where tracing fails."""
        weight = next(self.networks.parameters())
        height, width = self.config.image_size
        side = self.config.crop
        shape = (1, 3, side or height, side or width)
        example = torch.rand(shape, dtype=weight.dtype, device=weight.device)
        try:
            with torch.inference_mode():
                graphs = {
                    key: compile_for_inference(network, (example,), optimize=False)
                    for key, network in self.networks.items()
                }
        except (RuntimeError, TypeError, ValueError):
            return False
        self.eval()
        self._graphs = graphs
        return True

    def forward(
        self, images: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Features of `images`; the random crops draw from `generator` (or torch's global
        generator when none is given), so a seeded generator repeats them."""
        batches = [self._checked(images, camera) for camera in self.camera_names]
        lead = batches[0].shape[:-3]
        for camera, batch in zip(self.camera_names, batches, strict=True):
            if batch.shape[:-3] != lead:
                raise ImageError(
                    f"camera '{camera}': batch shape {tuple(batch.shape[:-3])} differs from "
                    f"camera '{self.camera_names[0]}' ({tuple(lead)})"
                )
        weight = next(self.networks.parameters())
        pixels = []
        for batch in batches:
            flat = batch.to(weight.device).reshape(-1, *batch.shape[-3:])
            cropped = self._cropped(flat, generator)
            pixels.append(cropped.permute(0, 3, 1, 2).to(weight.dtype).div_(255.0))
        run = self._runner
        if self.config.shared:  # every camera in one pass: (cameras * N, F) -> (N, cameras * F)
            features = run(SHARED)(torch.cat(pixels))
            features = features.reshape(len(pixels), -1, self.config.feature_dim).transpose(0, 1)
        else:
            features = torch.cat(
                [run(c)(x) for c, x in zip(self.camera_names, pixels, strict=True)], dim=-1
            )
        return features.reshape(*lead, self.output_dim)

    def _runner(self, key: str) -> nn.Module | torch.jit.ScriptModule:
        """The network under `key`, or its traced graph in evaluation mode."""
        graph = None if self.training else self._graphs.get(key)
        return graph if graph is not None else self.networks[key]

    def _checked(self, images: Mapping[str, torch.Tensor], camera: str) -> torch.Tensor:
        if camera not in images:
            present = ", ".join(sorted(map(str, images))) or "none"
            raise ImageError(f"camera '{camera}' missing from the observation (it has: {present})")
        batch = images[camera]
        if isinstance(batch, np.ndarray):
            batch = torch.from_numpy(batch)
        if not isinstance(batch, torch.Tensor):
            raise ImageError(
                f"camera '{camera}': images must be a tensor, not {type(batch).__name__}"
            )
        if batch.dtype != torch.uint8:
            raise ImageError(f"camera '{camera}': images must be uint8, not {batch.dtype}")
        if batch.ndim not in (4, 5):
            raise ImageError(
                f"camera '{camera}': images must be (B, H, W, 3) or (B, T, H, W, 3), "
                f"not shape {tuple(batch.shape)}"
            )
        if batch.shape[-1] != 3:
            raise ImageError(
                f"camera '{camera}': images must have 3 channels last (RGB), "
                f"not {batch.shape[-1]} (shape {tuple(batch.shape)})"
            )
        height, width = self.config.image_size
        if tuple(batch.shape[-3:-1]) != (height, width):
            raise ImageError(
                f"camera '{camera}': images must be {height}x{width} (image_size), "
                f"not {batch.shape[-3]}x{batch.shape[-2]}"
            )
        return batch

    def _cropped(self, images: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """(N, H, W, 3) images cut to (N, crop, crop, 3): at random in training, centered
        otherwise."""
        size = self.config.crop
        n, height, width, _ = images.shape
        if not size or (size, size) == (height, width):
            return images
        if not self.training:
            top, left = (height - size) // 2, (width - size) // 2
            return images[:, top : top + size, left : left + size]
        device = generator.device if generator is not None else torch.device("cpu")
        tops = torch.randint(0, height - size + 1, (n,), generator=generator, device=device)
        lefts = torch.randint(0, width - size + 1, (n,), generator=generator, device=device)
        offsets = torch.arange(size, device=images.device)
        rows = tops.to(images.device)[:, None] + offsets  # (N, crop)
        cols = lefts.to(images.device)[:, None] + offsets
        samples = torch.arange(n, device=images.device)[:, None, None]
        return images[samples, rows[:, :, None], cols[:, None, :]]

    def load_frozen(self, path: str | Path) -> None:
        """Load the networks' weights from a safetensors file and keep them fixed.

        The file holds one network's state_dict (its keys as `network(camera).state_dict()`
        names them), which every camera's network takes, or, with one network per camera,
        each camera's under the prefix `<camera>.` (as `networks.state_dict()` names them).
        """
        from vqbet_cli.artifacts.files import load_tensors

        tensors = load_tensors(Path(path))
        own = self.networks[next(iter(self.networks))].state_dict()
        per_camera = not self.config.shared and any(
            key.startswith(f"{camera}.") for key in tensors for camera in self.camera_names
        )
        if per_camera:
            parts = {
                camera: {
                    k[len(camera) + 1 :]: v
                    for k, v in tensors.items()
                    if k.startswith(f"{camera}.")
                }
                for camera in self.camera_names
            }
            for camera, part in parts.items():
                _check_fits(path, part, own, f"{camera}.", self.config.kind)
            leftover = sorted(
                k for k in tensors if not any(k.startswith(f"{c}.") for c in self.camera_names)
            )
            if leftover:
                raise EncoderWeightsError(
                    f"{path}: tensors for no camera of {list(self.camera_names)}: "
                    f"{_listing(leftover)}"
                )
            for camera, part in parts.items():
                self.networks[camera].load_state_dict(part)
        else:
            _check_fits(path, tensors, own, "", self.config.kind)
            for network in self.networks.values():
                network.load_state_dict(tensors)
        for parameter in self.networks.parameters():
            parameter.requires_grad_(False)
        self.frozen = True
        self.networks.eval()


def _check_fits(
    path: str | Path,
    tensors: Mapping[str, torch.Tensor],
    own: Mapping[str, torch.Tensor],
    prefix: str,
    kind: str,
) -> None:
    """Refuse `tensors` unless they have `own`'s keys, each with its shape."""
    missing = sorted(set(own) - set(tensors))
    unexpected = sorted(set(tensors) - set(own))
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"missing {_listing([prefix + k for k in missing])}")
        if unexpected:
            parts.append(f"unexpected {_listing([prefix + k for k in unexpected])}")
        raise EncoderWeightsError(
            f"{path}: not the weights of a {kind} encoder ({'; '.join(parts)})"
        )
    for key, value in own.items():
        if tuple(tensors[key].shape) != tuple(value.shape):
            raise EncoderWeightsError(
                f"{path}: {prefix}{key} has shape {tuple(tensors[key].shape)}, the {kind} "
                f"encoder's is {tuple(value.shape)} (another kind or feature_dim?)"
            )


def _listing(keys: Sequence[str], most: int = 4) -> str:
    shown = ", ".join(keys[:most])
    return shown if len(keys) <= most else f"{shown} and {len(keys) - most} more"
