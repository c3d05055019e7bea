"""The action tokenizer: MLP encoder, residual VQ, MLP decoder over action chunks."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.config import TokenizerConfig
from vqbet_cli.models.mlp import mlp
from vqbet_cli.models.normalize import Normalizer
from vqbet_cli.models.rvq import ResidualVQ


class ActionTokenizer(nn.Module):
    """Maps an action chunk (n, A) in environment units to N_q codes and back.

    Chunks are normalised per action dimension before the encoder; `decode` returns
    normalised chunks and `to_actions` turns them back into environment units.
    """

    def __init__(self, cfg: TokenizerConfig, action_dim: int) -> None:
        super().__init__()
        self.cfg, self.action_dim = cfg, action_dim
        # How often each code combination occurs in the training chunks (K^N_q,), where the
        # artefact records it: what dead-code masking keeps. Not part of the weights.
        self.combo_counts: torch.Tensor | None = None
        flat = cfg.chunk * action_dim
        self.normalizer = Normalizer(action_dim)
        self.encoder = mlp([flat, cfg.hidden_dim, cfg.hidden_dim, cfg.latent_dim], nn.ReLU)
        self.decoder = mlp([cfg.latent_dim, cfg.hidden_dim, cfg.hidden_dim, flat], nn.ReLU)
        self.rvq = ResidualVQ(
            cfg.layers,
            cfg.codebook_size,
            cfg.latent_dim,
            cfg.ema_decay,
            cfg.kmeans_init,
            cfg.dead_code_threshold,
        )

    def _flat(self, chunks: torch.Tensor) -> torch.Tensor:
        return self.normalizer(chunks).reshape(*chunks.shape[:-2], -1)

    def forward(
        self, chunks: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Training loss for chunks (B, n, A): L1 reconstruction + weighted commitment."""
        target = self._flat(chunks)
        z_q, codes, commitment = self.rvq(self.encoder(target), generator=generator)
        recon = self.decoder(z_q)
        l1 = F.l1_loss(recon, target)
        loss = l1 + self.cfg.commitment_weight * commitment
        return loss, {"l1_norm": l1.detach(), "commitment": commitment.detach(), "codes": codes}

    @torch.no_grad()
    def encode(self, chunks: torch.Tensor) -> torch.Tensor:
        """Codes (..., N_q) of chunks (..., n, A) in environment units."""
        # Always in full precision: under a policy's bf16 autocast, rounded distances would
        # give some chunks other codes than the tokenizer's own.
        with torch.autocast(chunks.device.type, enabled=False):
            flat = self._flat(chunks)
            shape = flat.shape[:-1]
            _, codes, _ = self.rvq(self.encoder(flat.reshape(-1, flat.shape[-1])), update=False)
        return codes.reshape(*shape, -1)

    def decode(self, codes: torch.Tensor) -> torch.Tensor:
        """Normalised flat chunks (..., n*A) decoded from codes (..., N_q)."""
        with torch.autocast(codes.device.type, enabled=False):
            return self.decoder(self.rvq.decode_codes(codes))

    def decoder_weight(self) -> torch.Tensor:
        """A decoder parameter: where, and in which precision, the decoder runs."""
        return next(self.decoder.parameters())

    @torch.no_grad()
    def decoded_table(self, device: torch.device | str | None = None) -> torch.Tensor:
        """Normalised flat chunks (K^N_q, n*A) of every code combination, row
        `combination_index(codes)`: with the tokenizer frozen, a lookup in it replaces the
        decoder for any number of rows. `device`: where the codes are (default: the
        decoder's)."""
        device = self.decoder_weight().device if device is None else torch.device(device)
        k, layers = self.cfg.codebook_size, self.cfg.layers
        return self.decode(all_combinations(k, layers, device))

    def to_actions(self, flat_norm: torch.Tensor) -> torch.Tensor:
        """Normalised flat chunks (..., n*A) -> chunks (..., n, A) in environment units."""
        chunk = flat_norm.reshape(*flat_norm.shape[:-1], self.cfg.chunk, self.action_dim)
        return self.normalizer.inverse(chunk)

    @torch.no_grad()
    def reconstruct(self, chunks: torch.Tensor) -> torch.Tensor:
        return self.to_actions(self.decode(self.encode(chunks)))

    def count_combinations(self, codes: torch.Tensor) -> torch.Tensor:
        """Occurrences (K^N_q,) of each code combination among codes (N, N_q)."""
        k = self.cfg.codebook_size
        return torch.bincount(combination_index(codes, k), minlength=k**self.cfg.layers)

    def seen_combinations(self) -> torch.Tensor:
        """(K^N_q,) True for the code combinations the training data used."""
        from vqbet_cli.errors import ArtifactError

        if self.combo_counts is None:
            raise ArtifactError(
                "this tokenizer does not record which code combinations its data used "
                "(trained before dead-code masking); retrain it to mask dead codes"
            )
        return self.combo_counts > 0


def all_combinations(codebook_size: int, layers: int, device: torch.device) -> torch.Tensor:
    """(K^L, L) every code combination, in the flat order of `combination_index`."""
    grids = torch.meshgrid(*[torch.arange(codebook_size, device=device)] * layers, indexing="ij")
    return torch.stack([g.reshape(-1) for g in grids], dim=1)


def combination_index(codes: torch.Tensor, codebook_size: int) -> torch.Tensor:
    """Flat index of each row's code combination (..., N_q) -> (...), layer 0 most significant."""
    index = torch.zeros(codes.shape[:-1], dtype=torch.long, device=codes.device)
    for layer in range(codes.shape[-1]):
        index = index * codebook_size + codes[..., layer]
    return index
