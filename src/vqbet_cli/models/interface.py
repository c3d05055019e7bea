"""The part of the policy-model interface (see `Policy`) that every baseline shares."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


class WindowChunkModel(nn.Module):
    """A policy model whose config names its observation window and action chunk.

    Subclasses set `cfg` and provide `obs_dim`, `action_dim` and `predict`; those drawing
    random numbers at inference override `random_numbers`. A goal-conditioned model
    (`goal_window` g > 0) reads windows of g goal observations followed by its h
    observations, (B, g + h, O); its loss is given chunks for the h positions only."""

    cfg: Any
    goal_window: int = 0

    @property
    def chunk(self) -> int:
        return int(self.cfg.chunk)

    @property
    def obs_window(self) -> int:
        return int(self.cfg.obs_window)

    @property
    def tokens(self) -> int:
        """Observation tokens one prediction reads: the goal's, then the window's."""
        return self.goal_window + self.obs_window

    @property
    def random_numbers(self) -> int:
        return 0

    @property
    def default_execution(self) -> tuple[str, int]:
        """How a policy executes this model's chunks unless its sampling says otherwise:
        the chunk mode and the actions executed per prediction in "receding" mode."""
        return "average", self.chunk

    def inference_modules(self) -> list[nn.Module]:
        return []

    def fixed_targets(self, chunks: torch.Tensor) -> dict[str, torch.Tensor]:
        """What `loss` derives from target chunks (N, n, A) through parts that do not train
        (VQ-BeT's codes, BeT's bins), one (N, ...) tensor per keyword of `loss`. Training
        computes them once per distinct chunk instead of at every step; none by default."""
        return {}


class UniformSampling(nn.Module):
    """`model.predict` given uniforms, as one module `(obs, uniforms, temperature) ->
    (chunks, codes)` that `Policy` traces and freezes: for models whose prediction has no
    control flow that depends on the data or on the temperature's value (BC, Diffusion
    Policy). The temperature arrives as a tensor and is passed through as one."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, obs: torch.Tensor, uniforms: torch.Tensor, temperature: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.predict(obs, temperature, uniforms=uniforms)
