"""The part of the policy-model interface (see `Policy`) that every baseline shares."""

from __future__ import annotations

from typing import Any

from torch import nn


class WindowChunkModel(nn.Module):
    """A policy model whose config names its observation window and action chunk.

    Subclasses set `cfg` and provide `obs_dim`, `action_dim` and `predict`; those drawing
    random numbers at inference override `random_numbers`."""

    cfg: Any

    @property
    def chunk(self) -> int:
        return int(self.cfg.chunk)

    @property
    def obs_window(self) -> int:
        return int(self.cfg.obs_window)

    @property
    def random_numbers(self) -> int:
        return 0

    def inference_modules(self) -> list[nn.Module]:
        return []
