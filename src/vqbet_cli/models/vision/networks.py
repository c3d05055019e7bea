"""The image networks: spatial-softmax keypoints, a GroupNorm ResNet-18 and a compact CNN.

Each maps float images (N, 3, H, W) in [0, 1] to features (N, feature_dim): a convolutional
trunk, keypoints of its last feature map, and a linear layer.
"""

from __future__ import annotations

import torch
from torch import nn

from vqbet_cli.models.mlp import mlp
from vqbet_cli.models.vision.config import COMPACT_CHANNELS

GROUP_WIDTH = 16  # channels per GroupNorm group, Diffusion Policy's choice
RESNET_KEYPOINTS = 32
COMPACT_KEYPOINTS = 32


def group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // GROUP_WIDTH), channels)


def spatial_expectation(
    features: torch.Tensor, temperature: torch.Tensor | float = 1.0
) -> torch.Tensor:
    """Expected (x, y) of each channel's softmax over its H x W map: (N, C, H, W) -> (N, C, 2).

    x runs from -1 at the left column to +1 at the right one, y from -1 at the top row to +1
    at the bottom one, as in robomimic's SpatialSoftmax.
    """
    n, c, h, w = features.shape
    attention = torch.softmax(features.reshape(n, c, h * w) / temperature, dim=-1)
    attention = attention.reshape(n, c, h, w)
    xs = torch.linspace(-1.0, 1.0, w, dtype=features.dtype, device=features.device)
    ys = torch.linspace(-1.0, 1.0, h, dtype=features.dtype, device=features.device)
    expected_x = (attention.sum(dim=2) * xs).sum(dim=-1)
    expected_y = (attention.sum(dim=3) * ys).sum(dim=-1)
    return torch.stack((expected_x, expected_y), dim=-1)


class SpatialSoftmax(nn.Module):
    """Keypoints of a feature map (Finn et al.'s deep spatial autoencoders, as robomimic and
    Diffusion Policy use them): a 1x1 convolution to `num_keypoints` channels, then each
    channel's expected (x, y) under a softmax over its map. Output (N, 2 * num_keypoints),
    ordered x0, y0, x1, y1, ...
    """

    def __init__(
        self,
        in_channels: int,
        num_keypoints: int,
        temperature: float = 1.0,
        learnable_temperature: bool = False,
    ) -> None:
        super().__init__()
        if in_channels < 1 or num_keypoints < 1:
            raise ValueError(
                f"SpatialSoftmax needs in_channels and num_keypoints >= 1, "
                f"got {in_channels} and {num_keypoints}"
            )
        if not temperature > 0:
            raise ValueError(f"SpatialSoftmax temperature must be > 0, got {temperature}")
        self.num_keypoints = num_keypoints
        self.proj = nn.Conv2d(in_channels, num_keypoints, kernel_size=1)
        value = torch.tensor([float(temperature)])
        if learnable_temperature:
            self.temperature = nn.Parameter(value)
        else:
            self.register_buffer("temperature", value)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        points = spatial_expectation(self.proj(features), self.temperature)
        return points.flatten(1)


class BasicBlock(nn.Module):
    """ResNet's two-convolution residual block, GroupNorm in place of BatchNorm."""

    def __init__(self, in_channels: int, channels: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, stride, padding=1, bias=False)
        self.bn1 = group_norm(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, padding=1, bias=False)
        self.bn2 = group_norm(channels)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, channels, 1, stride, bias=False), group_norm(channels)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18GN(nn.Module):
    """ResNet-18 (BasicBlock x [2, 2, 2, 2], 64-128-256-512 channels) with GroupNorm, its
    last feature map read by SpatialSoftmax(512, 32) instead of a global average pool.

    The trunk's weights are named as torchvision's resnet18 names them (`conv1`, `bn1`,
    `layer1.0.conv1`, ...; the norms keep the `bn` names, as in Diffusion Policy's
    checkpoints), so weights from one map onto it by their names.
    """

    def __init__(self, feature_dim: int, keypoints: int = RESNET_KEYPOINTS) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = group_norm(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        widths = (64, 128, 256, 512)
        in_channels = 64
        for index, width in enumerate(widths):
            stride = 1 if index == 0 else 2
            layer = nn.Sequential(
                BasicBlock(in_channels, width, stride), BasicBlock(width, width, 1)
            )
            self.add_module(f"layer{index + 1}", layer)
            in_channels = width
        self.keypoints = SpatialSoftmax(in_channels, keypoints)
        self.head = mlp([2 * keypoints, feature_dim])

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(images))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.head(self.keypoints(x))


class CompactCNN(nn.Module):
    """A four-layer CNN for CPUs: 3x3 convolutions with stride 2 (32-64-64-128 channels),
    each followed by GroupNorm and ReLU, then SpatialSoftmax(128, 32) and a linear layer."""

    def __init__(
        self,
        feature_dim: int,
        channels: tuple[int, ...] = COMPACT_CHANNELS,
        keypoints: int = COMPACT_KEYPOINTS,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        in_channels = 3
        for width in channels:
            layers += [
                nn.Conv2d(in_channels, width, 3, stride=2, padding=1),
                group_norm(width),
                nn.ReLU(inplace=True),
            ]
            in_channels = width
        self.convs = nn.Sequential(*layers)
        self.keypoints = SpatialSoftmax(in_channels, keypoints)
        self.head = mlp([2 * keypoints, feature_dim])

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.head(self.keypoints(self.convs(images)))


def build_network(
    kind: str, feature_dim: int, channels: tuple[int, ...] = COMPACT_CHANNELS
) -> nn.Module:
    """One camera's network of the given `EncoderConfig.kind` (`channels`: compact's)."""
    if kind == "resnet18":
        return ResNet18GN(feature_dim)
    if kind == "compact":
        return CompactCNN(feature_dim, channels)
    raise ValueError(f"unknown image encoder kind {kind!r} (known: compact, resnet18)")


def count_parameters(module: nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)
