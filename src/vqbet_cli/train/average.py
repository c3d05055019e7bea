"""An exponential moving average of a model's weights, as Diffusion Policy trains with.

The average is a copy of the model whose parameters follow the trained ones with a decay
that grows with the step (Chi et al.'s schedule, after Karras et al.):
    decay = clamp(1 - (1 + step) ** -power, 0, max_decay).
Early steps therefore copy the weights almost outright, and later ones average over about
1 / (1 - decay) steps. Buffers (the normalisers) are copied, not averaged.
"""

from __future__ import annotations

import copy

import torch


def average_decay(step: int, power: float, max_decay: float) -> float:
    """The decay applied after optimisation step `step` (0-based)."""
    return min(max(1.0 - (1.0 + step) ** -power, 0.0), max_decay)


class WeightAverage:
    """The averaged copy of `model`; `update` after each optimiser step."""

    def __init__(self, model: torch.nn.Module, power: float, max_decay: float) -> None:
        self.power, self.max_decay = power, max_decay
        self.model = copy.deepcopy(model).eval()
        for param in self.model.parameters():
            param.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: torch.nn.Module, step: int) -> None:
        decay = average_decay(step, self.power, self.max_decay)
        for averaged, current in zip(self.model.parameters(), model.parameters(), strict=True):
            averaged.mul_(decay).add_(current.detach(), alpha=1.0 - decay)
        for averaged, current in zip(self.model.buffers(), model.buffers(), strict=True):
            averaged.copy_(current)
