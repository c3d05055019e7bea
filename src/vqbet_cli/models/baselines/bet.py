"""Behavior Transformer (BeT): k-means action bins, a GPT, bin classification and offsets.

The chunk of every window position is assigned to its nearest bin centre; the GPT's
features give a focal-loss classification over the bins and, per bin, the residual from
that centre to the chunk. At inference a bin is drawn and its predicted offset added.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.config import BeTConfig
from vqbet_cli.errors import DataError
from vqbet_cli.models.gpt import GPT
from vqbet_cli.models.heads import focal_loss, head_mlp
from vqbet_cli.models.interface import WindowChunkModel
from vqbet_cli.models.kmeans import kmeans
from vqbet_cli.models.normalize import Normalizer


class BeTPolicy(WindowChunkModel):
    """BeT over observation windows; one uniform number per row picks the bin."""

    def __init__(self, cfg: BeTConfig, obs_dim: int, action_dim: int, goal_window: int = 0) -> None:
        super().__init__()
        self.cfg, self.obs_dim, self.goal_window = cfg, obs_dim, goal_window
        self._action_dim = action_dim
        flat = cfg.chunk * action_dim
        self.obs_normalizer = Normalizer(obs_dim)
        self.action_normalizer = Normalizer(action_dim)
        # Bin centres in normalised flat-chunk units: a buffer, saved with the weights.
        self.register_buffer("centres", torch.zeros(cfg.bins, flat))
        self.gpt = GPT(obs_dim, self.tokens, cfg.n_layer, cfg.n_head, cfg.n_embd, cfg.dropout)
        self.bin_head = head_mlp(cfg.n_embd, cfg.head_hidden, cfg.bins)
        self.offset_head = head_mlp(cfg.n_embd, cfg.head_hidden, cfg.bins * flat)

    # The policy-model interface `Policy` runs.
    @property
    def action_dim(self) -> int:
        return self._action_dim

    @property
    def random_numbers(self) -> int:
        return 1

    def fit_bins(self, chunks: np.ndarray) -> None:
        """Set the bin centres by k-means on training chunks (N, n, A) in environment units
        (the action normaliser must be fitted first)."""
        flat = self.action_normalizer(torch.from_numpy(np.asarray(chunks, np.float32)))
        bins = self.cfg.bins
        if len(flat) < bins:
            raise DataError(
                f"BeT needs at least {bins} training chunks for {bins} bins, got {len(flat)}"
            )
        generator = torch.Generator().manual_seed(self.cfg.kmeans_seed)
        centres = kmeans(flat.flatten(1).double(), bins, self.cfg.kmeans_iters, generator)
        self.centres.copy_(centres)

    def assign(self, flat: torch.Tensor) -> torch.Tensor:
        """The nearest bin (N,) of normalised flat chunks (N, n*A)."""
        return torch.cdist(flat, self.centres.to(flat.dtype)).argmin(-1)

    def _heads(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Bin logits (N, k) and every bin's offset (N, k, n*A) for features (N, C)."""
        offsets = self.offset_head(feats).view(-1, self.cfg.bins, self.chunk * self.action_dim)
        return self.bin_head(feats), offsets

    @torch.no_grad()
    def fixed_targets(self, chunks: torch.Tensor) -> dict[str, torch.Tensor]:
        """The nearest k-means bin (N,) of target chunks (N, n, A): the centres do not train."""
        return {"bins": self.assign(self.action_normalizer(chunks).flatten(1))}

    def loss(
        self, obs: torch.Tensor, chunks: torch.Tensor, bins: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Loss for windows obs (B, g + h, O) and each observation position's action chunk
        (B, h, n, A); `bins` (B, h): those chunks' bins where already known
        (`fixed_targets`). The g goal positions predict nothing."""
        feats = self.gpt(self.obs_normalizer(obs))[:, -chunks.shape[1] :]
        feats = feats.flatten(0, 1)  # (B*h, C)
        target = self.action_normalizer(chunks.flatten(0, 1)).flatten(1)  # (B*h, n*A)
        bins = self.assign(target) if bins is None else bins.flatten()
        logits, offsets = self._heads(feats)
        bin_loss = focal_loss(logits, bins, self.cfg.focal_gamma)
        offset = offsets[torch.arange(len(bins), device=bins.device), bins]
        offset_loss = F.mse_loss(self.centres[bins] + offset, target)
        loss = bin_loss + self.cfg.offset_weight * offset_loss
        with torch.no_grad():
            accuracy = float((logits.argmax(-1) == bins).float().mean())
        metrics = {
            "bin_focal": float(bin_loss.detach()),
            "bin_acc": accuracy,
            "offset_mse": float(offset_loss.detach()),
            "loss": float(loss.detach()),
        }
        return loss, metrics

    @torch.no_grad()
    def predict(
        self,
        obs: torch.Tensor,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        uniforms: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Action chunks (B, n, A) in environment units and their bins (B, 1), from the last
        position of observation windows (B, h, O).

        Temperature 0 takes the most likely bin. With `uniforms` (B, 1) in [0, 1) a row's
        bin is the inverse CDF of its distribution at its number, so it depends on that row
        alone; otherwise `generator` feeds torch.multinomial.
        """
        if temperature > 0 and uniforms is not None:
            return self.sample_with_uniforms(obs, uniforms, temperature)
        logits, offsets = self._heads(self.gpt.last_features(self.obs_normalizer(obs)))
        if temperature <= 0:
            bins = logits.argmax(-1)
        else:
            probs = F.softmax(logits / temperature, dim=-1)
            bins = torch.multinomial(probs, 1, generator=generator).squeeze(1)
        return self._chunks(offsets, bins), bins[:, None]

    def sample_with_uniforms(
        self, obs: torch.Tensor, uniforms: torch.Tensor, temperature: float | torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """`predict` at a temperature > 0 with uniforms (B, 1): each row's bin is the inverse
        CDF of its distribution at its number. No control flow depends on the data or on the
        temperature's value, so the sampling graph traces this very code."""
        logits, offsets = self._heads(self.gpt.last_features(self.obs_normalizer(obs)))
        probs = F.softmax(logits / temperature, dim=-1)
        below = probs.cumsum(-1) <= uniforms[:, :1].to(probs.dtype)
        bins = below.sum(-1).clamp(max=self.cfg.bins - 1)
        return self._chunks(offsets, bins), bins[:, None]

    def _chunks(self, offsets: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
        """Chunks (B, n, A) in environment units: each row's bin centre plus its offset."""
        # A gather rather than indexing by arange(B), so that a traced graph takes any B.
        rows = bins[:, None, None].expand(-1, 1, offsets.shape[-1])
        flat = self.centres.to(offsets.dtype)[bins] + offsets.gather(1, rows).squeeze(1)
        return self.action_normalizer.inverse(flat.view(-1, self.chunk, self.action_dim))

    def sampling_graph(self) -> nn.Module:
        """`predict` with uniforms as one traceable module `(obs, uniforms, temperature) ->
        (chunks, bins)`, which `Policy` traces and freezes as it does VQ-BeT's."""
        return BeTSampling(self)


class BeTSampling(nn.Module):
    """`BeTPolicy.sample_with_uniforms` as a module's forward, at a tensor temperature."""

    def __init__(self, model: BeTPolicy) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, obs: torch.Tensor, uniforms: torch.Tensor, temperature: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.sample_with_uniforms(obs, uniforms, temperature)
