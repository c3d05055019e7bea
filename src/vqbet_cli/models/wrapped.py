"""A method's model behind an observation encoder: the policy-model interface (see
`Policy`) passed through to the inner model, for `observed.EncodedModel` (cameras) and
`tokens.TokenModel` (typed tokens)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


class WrappedMethod(nn.Module):
    """`self.model` is the method's model; subclasses add the encoder and `obs_dim`."""

    model: nn.Module

    @property
    def cfg(self) -> Any:
        return self.model.cfg

    @property
    def action_dim(self) -> int:
        return int(self.model.action_dim)

    @property
    def chunk(self) -> int:
        return int(self.model.chunk)

    @property
    def obs_window(self) -> int:
        return int(self.model.obs_window)

    @property
    def random_numbers(self) -> int:
        return int(self.model.random_numbers)

    @property
    def default_execution(self) -> tuple[str, int]:
        return self.model.default_execution

    def fixed_targets(self, chunks: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.model.fixed_targets(chunks)
