"""VQ-BeT's sampling path as one traceable module: `(obs, uniforms, temperature) -> (chunks,
codes)`, with control flow that does not depend on the data, so `Policy` can trace and
freeze it.

Two forms compute what `VQBeT.predict` computes with uniforms (the same codes; actions equal
to float64 rounding, tested):
- `GeneralSampling` runs the model's own heads; it serves every configuration
  (autoregressive codes, dead-code masking).
- `FusedSampling` serves the common one (independent code layers, no mask). Everything that
  does not depend on the observation is computed once when it is built: the heads' first
  layers are one matrix, their second layers one batched product, all layers' codes are
  drawn by one set of ops, the observation normalisation is folded into the GPT's input
  projection and the action un-normalisation into the decoded table and the offset head's
  last layer. At batch 1 on zoo:pusht that made the graph 4-6% faster (docs/results.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

if TYPE_CHECKING:
    from vqbet_cli.models.vqbet import VQBeT


def sampling_module(model: VQBeT) -> nn.Module:
    """The fastest module that computes `model`'s sampling for its configuration."""
    if model.code_heads.autoregressive or model.allowed_codes is not None:
        return GeneralSampling(model)
    return FusedSampling(model)


class GeneralSampling(nn.Module):
    """The model's own heads and sampling, with the decoder replaced by a table lookup."""

    def __init__(self, model: VQBeT) -> None:
        super().__init__()
        self.model = model
        # The tokenizer is not a submodule of the model; here it must be one to be traced.
        self.tokenizer = model.tokenizer
        # There are only K^L code combinations: their decoded chunks are computed once, and
        # a prediction looks its one up instead of running the decoder.
        k, layers = model.tokenizer.cfg.codebook_size, model.tokenizer.cfg.layers
        device = model.obs_normalizer.mean.device
        self.register_buffer("decoded", model.tokenizer.decoded_table(device))
        self.register_buffer("place", k ** torch.arange(layers - 1, -1, -1, device=device))
        allowed = model.allowed_codes
        self.register_buffer("allowed", None if allowed is None else allowed.to(device))

    def forward(
        self, obs: torch.Tensor, uniforms: torch.Tensor, temperature: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        model = self.model
        feats = model.last_features(obs)
        codes = model.code_heads.sample(feats, temperature, uniforms=uniforms, allowed=self.allowed)
        flat = self.decoded[(codes * self.place).sum(-1)]
        if model.offset_head is not None:
            flat = flat + model.offset_head(feats, codes)
        return self.tokenizer.to_actions(flat), codes


class FusedSampling(nn.Module):
    """Independent code layers without a mask; see the module's docstring."""

    def __init__(self, model: VQBeT) -> None:
        super().__init__()
        self.model = model
        tok = model.tokenizer
        self.layers, self.codebook_size = tok.cfg.layers, tok.cfg.codebook_size
        self.chunk, self.action_dim = tok.cfg.chunk, tok.action_dim
        flat = self.chunk * self.action_dim
        heads = list(model.code_heads.heads)
        offset = model.offset_head.net if model.offset_head is not None else None
        # Every head is Linear, GELU, Linear, GELU, Linear (heads.head_mlp).
        mlps = heads + ([offset] if offset is not None else [])
        self.hidden = heads[0][0].out_features
        device = model.obs_normalizer.mean.device
        # Action units: x * std + mean per dimension, tiled over the chunk's steps.
        std = tok.normalizer.std.repeat(self.chunk)
        mean = tok.normalizer.mean.repeat(self.chunk)
        k, layers = self.codebook_size, self.layers
        with torch.no_grad():
            # The observation normalisation folded into the GPT's input projection:
            # W (x - mean) / std + b = (W / std) x + (b - W (mean / std)).
            embed, norm = model.gpt.embed, model.obs_normalizer
            self.register_buffer("embed_w", embed.weight / norm.std)
            self.register_buffer("embed_b", embed.bias - embed.weight @ (norm.mean / norm.std))
            self.register_buffer("w1", torch.cat([m[0].weight for m in mlps]))
            self.register_buffer("b1", torch.cat([m[0].bias for m in mlps]))
            # Batched products take (heads, N, in) @ (heads, in, out).
            self.register_buffer("w2", torch.stack([m[2].weight.t() for m in mlps]))
            self.register_buffer("b2", torch.stack([m[2].bias for m in mlps])[:, None])
            self.register_buffer("w3", torch.stack([m[4].weight.t() for m in heads]))
            self.register_buffer("b3", torch.stack([m[4].bias for m in heads])[:, None])
            decoded = tok.decoded_table(device)
            self.register_buffer("decoded", decoded * std + mean)
            if offset is not None:
                # Offsets are added to normalised chunks: in action units they scale by std.
                w = offset[4].weight.view(layers * k, flat, -1) * std[None, :, None]
                self.register_buffer("offset_w", w.reshape(layers * k * flat, -1))
                b = offset[4].bias.view(layers * k, flat) * std
                self.register_buffer("offset_b", b.flatten())
        self.has_offset = offset is not None
        place = k ** torch.arange(layers - 1, -1, -1, device=device)
        self.register_buffer("place", place[:, None])
        self.register_buffer("first_row", (torch.arange(layers, device=device) * k)[:, None])

    def forward(
        self, obs: torch.Tensor, uniforms: torch.Tensor, temperature: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        embedded = F.linear(obs, self.embed_w, self.embed_b)
        feats = self.model.gpt.last_features_flat(embedded)  # (N, F)
        n = feats.shape[0]
        hidden = F.gelu(F.linear(feats, self.w1, self.b1))
        hidden = hidden.view(n, -1, self.hidden).transpose(0, 1)  # (heads, N, H)
        hidden = F.gelu(torch.baddbmm(self.b2, hidden, self.w2))
        logits = torch.baddbmm(self.b3, hidden[: self.layers], self.w3)  # (L, N, K)
        # Inverse CDF per layer, as CodeHeads.sample does with uniforms.
        below = F.softmax(logits / temperature, dim=-1).cumsum(-1) <= uniforms.t()[:, :, None]
        codes = below.sum(-1).clamp(max=self.codebook_size - 1)  # (L, N)
        chunks = self.decoded[(codes * self.place).sum(0)]  # (N, n*A)
        if self.has_offset:
            table = F.linear(hidden[self.layers], self.offset_w, self.offset_b)
            table = table.view(n, self.layers * self.codebook_size, -1)
            rows = (codes + self.first_row).t()[:, :, None].expand(-1, -1, table.shape[-1])
            chunks = chunks + table.gather(1, rows).sum(1)
        return chunks.view(n, self.chunk, self.action_dim), codes.t()
