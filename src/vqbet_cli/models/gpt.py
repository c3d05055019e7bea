"""A small causal transformer (minGPT-style) over a window of observation tokens."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.models.mlp import mlp


class CausalSelfAttention(nn.Module):
    def __init__(self, n_embd: int, n_head: int, dropout: float) -> None:
        super().__init__()
        self.n_head, self.dropout = n_head, dropout
        self.qkv = nn.Linear(n_embd, 3 * n_embd)
        self.proj = nn.Linear(n_embd, n_embd)
        self.resid_drop = nn.Dropout(dropout)

    def forward(
        self, x: torch.Tensor, last_only: bool = False, steps: int | None = None
    ) -> torch.Tensor:
        """(B, T, C) -> (B, T, C); `last_only`: only the last position's output (B, 1, C),
        which still attends to every position. With `steps`, x is flat, (B * steps, C), and
        so is the output ((B, C) with `last_only`): see `GPT.last_features_flat`."""
        flat = steps is not None
        b, t, c = (x.shape[0] // steps, steps, x.shape[1]) if flat else x.shape
        if flat and torch.onnx.is_in_onnx_export():
            return self._exported(x, b, t, c, last_only)
        # One view and one permute to (3, B, nh, T, hs): fewer ops than three of each.
        qkv = self.qkv(x).view(b, t, 3, self.n_head, c // self.n_head).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)
        if last_only:
            # The last query sees every key, so no causal mask is needed.
            q, t = q[:, :, -1:], 1
        y = F.scaled_dot_product_attention(
            q, k, v, is_causal=not last_only, dropout_p=self.dropout if self.training else 0.0
        )  # (B, nh, T, hs)
        y = y.transpose(1, 2).reshape((b * t, c) if flat else (b, t, c))
        return self.resid_drop(self.proj(y))

    def _exported(self, x: torch.Tensor, b: int, t: int, c: int, last_only: bool) -> torch.Tensor:
        """The flat form as ONNX's Attention takes it: queries, keys and values (B, T, C)
        with the heads named, not laid out, so the graph has no transposes around it.
        Eval mode only."""
        q, k, v = self.qkv(x).view(b, t, 3 * c).split(c, dim=-1)
        if last_only:
            q, t = q[:, -1:], 1
        y = torch.onnx.ops.attention(
            q, k, v, is_causal=not last_only, q_num_heads=self.n_head, kv_num_heads=self.n_head
        )[0]
        return self.proj(y.reshape(b * t, c))


class Block(nn.Module):
    def __init__(self, n_embd: int, n_head: int, dropout: float) -> None:
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(n_embd), nn.LayerNorm(n_embd)
        self.attn = CausalSelfAttention(n_embd, n_head, dropout)
        self.mlp = mlp([n_embd, 4 * n_embd, n_embd], output_dropout=dropout)

    def forward(
        self, x: torch.Tensor, last_only: bool = False, steps: int | None = None
    ) -> torch.Tensor:
        """(B, T, C) -> (B, T, C), or (B, 1, C) with `last_only`; flat with `steps` (see
        CausalSelfAttention)."""
        attended = self.attn(self.ln1(x), last_only, steps)
        if last_only:
            x = x.view(-1, steps, x.shape[-1])[:, -1] if steps is not None else x[:, -1:]
        x = x + attended
        return x + self.mlp(self.ln2(x))


class GPT(nn.Module):
    """Tokens (B, T, input_dim) -> features (B, T, n_embd); position t sees tokens <= t."""

    def __init__(
        self,
        input_dim: int,
        block_size: int,
        n_layer: int,
        n_head: int,
        n_embd: int,
        dropout: float,
    ) -> None:
        super().__init__()
        self.block_size = block_size
        self.embed = nn.Linear(input_dim, n_embd)
        self.pos = nn.Parameter(torch.zeros(1, block_size, n_embd))
        self.drop = nn.Dropout(dropout)
        self.blocks = nn.ModuleList(Block(n_embd, n_head, dropout) for _ in range(n_layer))
        self.ln_f = nn.LayerNorm(n_embd)
        self.apply(self._init_weights)
        # GPT-2's scaled init of the residual projections keeps deep stacks stable.
        for name, param in self.named_parameters():
            if name.endswith("proj.weight") or name.endswith("mlp.2.weight"):
                nn.init.normal_(param, 0.0, 0.02 / math.sqrt(2 * n_layer))

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, 0.0, 0.02)
            nn.init.zeros_(module.bias)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.from_embedding(self.embed(tokens))

    def last_features(self, tokens: torch.Tensor) -> torch.Tensor:
        """Features (B, n_embd) of the last position only: what predicting the next action
        needs. The last block then runs its projections and MLP on one position instead of
        T (8-10% of the network's time at batch 1 on zoo:pusht, docs/results.md)."""
        return self.last_features_flat(self.embed(tokens))

    def last_features_flat(self, embedded: torch.Tensor) -> torch.Tensor:
        """`from_embedding(embedded, last_only=True)[:, -1]` with the positions kept flat,
        (B * T, n_embd), between the blocks: every projection is then one 2-D product.
        The same arithmetic; an exported graph needs no reshapes around its products."""
        b, t, c = embedded.shape
        if t > self.block_size:
            raise ValueError(f"{t} tokens exceed the block size {self.block_size}")
        x = self.drop(embedded + self.pos[:, :t]).reshape(b * t, c)
        last = len(self.blocks) - 1
        for index, block in enumerate(self.blocks):
            x = block(x, index == last, steps=t)
        return self.ln_f(x)

    def from_embedding(self, embedded: torch.Tensor, last_only: bool = False) -> torch.Tensor:
        """The network after its input projection: embedded tokens (B, T, n_embd) ->
        features (B, T, n_embd), or (B, 1, n_embd) of the last position with `last_only`.
        (A sampling graph folds the normalisation into `embed`.)"""
        t = embedded.shape[1]
        if t > self.block_size:
            raise ValueError(f"{t} tokens exceed the block size {self.block_size}")
        x = self.drop(embedded + self.pos[:, :t])
        last = len(self.blocks) - 1
        for index, block in enumerate(self.blocks):
            x = block(x, last_only and index == last)
        return self.ln_f(x)


class LastFeatures(nn.Module):
    """`gpt.last_features` as a module's forward, for tracing the network as sampling runs it."""

    def __init__(self, gpt: GPT) -> None:
        super().__init__()
        self.gpt = gpt

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.gpt.last_features(tokens)
