"""Per-dimension standardisation of observations and actions, stored beside the weights."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

# Dimensions that never vary keep a unit scale instead of dividing by zero.
MIN_STD = 1e-6


class Normalizer(nn.Module):
    """x -> (x - mean) / std per dimension; buffers so they travel with the state dict."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    @classmethod
    def fit(cls, values: np.ndarray) -> Normalizer:
        flat = np.asarray(values, dtype=np.float64).reshape(-1, values.shape[-1])
        norm = cls(flat.shape[1])
        std = flat.std(axis=0)
        norm.mean.copy_(torch.from_numpy(flat.mean(axis=0)).float())
        norm.std.copy_(torch.from_numpy(np.where(std < MIN_STD, 1.0, std)).float())
        return norm

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def inverse(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean
