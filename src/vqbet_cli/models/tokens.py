"""Policies over typed tokens: each token type embedded on its own, empty object slots
masked, a few attention layers across the scene's tokens, one feature vector per step out.

The observation vector is a `TokenLayout` (envs/driving/tokens.py): fixed tokens (mission,
ego state, history) and object slots whose first number says whether the slot holds an
object. `TokenEncoder` standardises each token type by its own statistics (objects over
the present slots only), embeds it, lets the tokens attend to each other with the empty
slots masked out, and returns the fixed tokens' outputs beside the mean of the objects'.
`TokenModel` puts it in front of a method's model (VQ-BeT or a baseline), which reads the
features as its observation; the two train end to end, and the policy (`Policy`) runs the
pair as one graph over the flat observation, so evaluation, rollouts and deployment need
nothing else. A scene with fewer objects gives the same features whatever is padded after
them (tested), so the slot count is a maximum, not a size the data must have.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.config import TokenConfig
from vqbet_cli.envs.driving.tokens import TokenLayout
from vqbet_cli.models.wrapped import WrappedMethod

MIN_STD = 1e-3


def token_layout(config: TokenConfig) -> TokenLayout:
    """The layout a token config names; a KeyError names the known ones (config.validate
    has checked the name)."""
    from vqbet_cli.envs.driving.tokens import LAYOUT

    return {"driving": LAYOUT}[config.layout]


class TokenBlock(nn.Module):
    """Pre-norm self-attention and MLP over (B, T, D) tokens; `keep` (B, T) masks keys."""

    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.norm2 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(
            nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width)
        )
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(b, t, 3, self.heads, d // self.heads).unbind(2)
        q, k, v = (y.transpose(1, 2) for y in (q, k, v))  # (B, heads, T, d/heads)
        # Additive mask: empty slots get -inf as keys; the fixed tokens are always kept,
        # so every query has something to attend to.
        bias = torch.zeros(keep.shape, dtype=x.dtype, device=x.device)
        bias = bias.masked_fill(~keep, float("-inf"))[:, None, None, :]
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        x = x + self.dropout(self.proj(y.transpose(1, 2).reshape(b, t, d)))
        return x + self.dropout(self.mlp(self.norm2(x)))


class TokenEncoder(nn.Module):
    """Observation vectors (..., layout.width) -> features (..., output_dim)."""

    def __init__(self, config: TokenConfig, layout: TokenLayout) -> None:
        super().__init__()
        self.config, self.layout = config, layout
        width = config.width
        self.fixed_widths = [w for _, w in layout.fixed]
        self.fixed_embed = nn.ModuleList(nn.Linear(w, width) for w in self.fixed_widths)
        self.object_embed = nn.Linear(layout.object_width - 1, width)
        self.type_embed = nn.Parameter(torch.zeros(len(layout.fixed) + 1, width))
        self.blocks = nn.ModuleList(
            TokenBlock(width, config.heads, config.dropout) for _ in range(config.layers)
        )
        self.norm = nn.LayerNorm(width)
        self.register_buffer("fixed_mean", torch.zeros(layout.fixed_width))
        self.register_buffer("fixed_std", torch.ones(layout.fixed_width))
        self.register_buffer("object_mean", torch.zeros(layout.object_width - 1))
        self.register_buffer("object_std", torch.ones(layout.object_width - 1))

    @property
    def output_dim(self) -> int:
        return (len(self.layout.fixed) + 1) * self.config.width

    def fit(self, obs: np.ndarray) -> None:
        """Each token type's mean and scale from training observations (N, width): the
        fixed tokens per number, the objects' numbers over the present slots only."""
        obs = np.asarray(obs, dtype=np.float64).reshape(-1, self.layout.width)
        fixed = obs[:, : self.layout.fixed_width]
        slots = obs[:, self.layout.fixed_width :].reshape(
            -1, self.layout.max_objects, self.layout.object_width
        )
        present = slots[slots[..., 0] > 0.5][:, 1:]
        if not len(present):
            present = np.zeros((1, self.layout.object_width - 1))
        for values, mean, std in (
            (fixed, self.fixed_mean, self.fixed_std),
            (present, self.object_mean, self.object_std),
        ):
            mean.copy_(torch.from_numpy(values.mean(axis=0)).to(mean.dtype))
            spread = values.std(axis=0)
            std.copy_(torch.from_numpy(np.where(spread < MIN_STD, 1.0, spread)).to(std.dtype))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lead = obs.shape[:-1]
        obs = obs.reshape(-1, obs.shape[-1])
        layout = self.layout
        fixed = (obs[:, : layout.fixed_width] - self.fixed_mean) / self.fixed_std
        slots = obs[:, layout.fixed_width :].reshape(-1, layout.max_objects, layout.object_width)
        keep_objects = slots[..., 0] > 0.5
        objects = (slots[..., 1:] - self.object_mean) / self.object_std
        # Empty slots embed zeros: masked as keys, and left out of the mean below.
        objects = objects * keep_objects[..., None].to(objects.dtype)
        tokens = [
            embed(part)[:, None, :]
            for embed, part in zip(
                self.fixed_embed, torch.split(fixed, self.fixed_widths, dim=-1), strict=True
            )
        ]
        x = torch.cat([*tokens, self.object_embed(objects)], dim=1)
        kinds = len(layout.fixed)
        x = x + torch.cat(
            [self.type_embed[:kinds], self.type_embed[kinds:].expand(layout.max_objects, -1)]
        )
        always = torch.ones(x.shape[0], kinds, dtype=torch.bool, device=x.device)
        keep = torch.cat([always, keep_objects], dim=1)
        for block in self.blocks:
            x = block(x, keep)
        x = self.norm(x)
        weights = keep_objects.to(x.dtype)[..., None]
        pooled = (x[:, kinds:] * weights).sum(1) / weights.sum(1).clamp(min=1.0)
        features = torch.cat([x[:, :kinds].flatten(1), pooled], dim=-1)
        return features.reshape(*lead, -1)


class _TokenSampling(nn.Module):
    """The policy's sampling graph over raw observations: encoder, then the method's graph."""

    def __init__(self, encoder: TokenEncoder, graph: nn.Module) -> None:
        super().__init__()
        self.encoder, self.graph = encoder, graph

    def forward(self, obs: torch.Tensor, uniforms: torch.Tensor, temperature: torch.Tensor) -> Any:
        return self.graph(self.encoder(obs), uniforms, temperature)


class TokenModel(WrappedMethod):
    """A method's model behind a `TokenEncoder`: the policy-model interface (see `Policy`)
    over flat token observations; the inner model's observation normaliser is the
    identity (the encoder standardises each token type)."""

    def __init__(self, encoder: TokenEncoder, model: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.model = model

    @property
    def obs_dim(self) -> int:
        return int(self.encoder.layout.width)

    def inference_modules(self) -> list[nn.Module]:
        return [self.encoder, *self.model.inference_modules()]

    def loss(
        self, obs: torch.Tensor, chunks: torch.Tensor, **fixed: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, float]]:
        return self.model.loss(self.encoder(obs), chunks, **fixed)

    def predict(self, obs: torch.Tensor, temperature: float, **kwargs: Any) -> Any:
        return self.model.predict(self.encoder(obs), temperature, **kwargs)

    def sampling_graph(self) -> nn.Module:
        return _TokenSampling(self.encoder, self.model.sampling_graph())

    def mask_dead_codes(self) -> None:
        if not hasattr(self.model, "mask_dead_codes"):
            raise AttributeError("mask_dead_codes")
        self.model.mask_dead_codes()
