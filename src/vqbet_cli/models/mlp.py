"""The multi-layer perceptron every model builds its MLPs with."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from itertools import pairwise

from torch import nn


def mlp(
    sizes: Sequence[int],
    activation: Callable[[], nn.Module] = nn.GELU,
    dropout: float = 0.0,
    output_dropout: float | None = None,
) -> nn.Sequential:
    """Linear layers from sizes[0] through the hidden widths to sizes[-1].

    Each hidden layer is followed by `activation()` and, where `dropout` > 0, a Dropout;
    the output layer is linear, followed by a Dropout only where `output_dropout` is given
    (even at 0). These are the Sequential's only children, numbered in that order, so the
    weights' names (`0.weight`, `2.weight`, ...) are those saved artefacts hold.
    """
    if len(sizes) < 2:
        raise ValueError(f"an MLP needs an input and an output size, got {list(sizes)}")
    modules: list[nn.Module] = []
    for index, (width_in, width_out) in enumerate(pairwise(sizes)):
        modules.append(nn.Linear(width_in, width_out))
        if index < len(sizes) - 2:
            modules.append(activation())
            if dropout:
                modules.append(nn.Dropout(dropout))
    if output_dropout is not None:
        modules.append(nn.Dropout(output_dropout))
    return nn.Sequential(*modules)
