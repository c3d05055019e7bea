"""A tiny untrained VQ-BeT (observations of 5 numbers, actions of 2) for model tests."""

from __future__ import annotations

from typing import Any

import torch

from vqbet_cli.config import TokenizerConfig, VQBeTConfig
from vqbet_cli.models.tokenizer import ActionTokenizer
from vqbet_cli.models.vqbet import VQBeT


def tiny_vqbet(chunk: int = 2, layers: int = 2, **policy: Any) -> VQBeT:
    """Seeded weights; `policy` overrides the VQBeTConfig fields."""
    torch.manual_seed(0)
    tok = ActionTokenizer(
        TokenizerConfig(chunk=chunk, layers=layers, codebook_size=4, latent_dim=8, hidden_dim=16),
        2,
    )
    cfg = VQBeTConfig(
        **{"obs_window": 3, "n_layer": 1, "n_head": 2, "n_embd": 16, "head_hidden": 16}
        | {"dropout": 0.0}
        | policy
    )
    return VQBeT(cfg, 5, tok)
