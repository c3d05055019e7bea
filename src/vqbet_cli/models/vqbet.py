"""VQ-BeT: a GPT over observations predicting residual-VQ codes and an offset."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.config import VQBeTConfig
from vqbet_cli.models.gpt import GPT
from vqbet_cli.models.heads import CodeHeads, OffsetHead, focal_loss
from vqbet_cli.models.interface import WindowChunkModel
from vqbet_cli.models.normalize import Normalizer
from vqbet_cli.models.sampling_graph import sampling_module
from vqbet_cli.models.tokenizer import ActionTokenizer, combination_index


class VQBeT(WindowChunkModel):
    """The trainable part of the policy; the tokenizer is held frozen beside it."""

    def __init__(
        self, cfg: VQBeTConfig, obs_dim: int, tokenizer: ActionTokenizer, goal_window: int = 0
    ) -> None:
        super().__init__()
        self.cfg, self.obs_dim, self.goal_window = cfg, obs_dim, goal_window
        tcfg = tokenizer.cfg
        self.obs_normalizer = Normalizer(obs_dim)
        # Goal tokens come first in the GPT's block, embedded as observations are.
        self.gpt = GPT(obs_dim, self.tokens, cfg.n_layer, cfg.n_head, cfg.n_embd, cfg.dropout)
        self.code_heads = CodeHeads(
            cfg.n_embd, tcfg.layers, tcfg.codebook_size, cfg.head_hidden, cfg.autoregressive
        )
        self.offset_head = (
            OffsetHead(
                cfg.n_embd,
                tcfg.layers,
                tcfg.codebook_size,
                tcfg.chunk * tokenizer.action_dim,
                cfg.head_hidden,
            )
            if cfg.offset
            else None
        )
        # Not a submodule: the tokenizer's weights are saved in their own artefact.
        self.__dict__["tokenizer"] = tokenizer
        tokenizer.requires_grad_(False)
        # Dead-code masking at inference (`mask_dead_codes`): the code combinations that may
        # be sampled, (K^N_q,) bool, or None for all.
        self.allowed_codes: torch.Tensor | None = None

    @property
    def tokenizer(self) -> ActionTokenizer:
        return self.__dict__["tokenizer"]

    # What `Policy` needs of any policy model beyond WindowChunkModel's defaults.
    @property
    def chunk(self) -> int:
        return self.tokenizer.cfg.chunk

    @property
    def action_dim(self) -> int:
        return self.tokenizer.action_dim

    @property
    def random_numbers(self) -> int:
        """Uniform numbers one prediction of one row consumes: one per code layer."""
        return self.tokenizer.cfg.layers

    def inference_modules(self) -> list[nn.Module]:
        """Modules outside this one that inference uses (moved with it by `Policy`)."""
        return [self.tokenizer]

    def mask_dead_codes(self, on: bool = True) -> None:
        """Sample only the code combinations the tokenizer's training data used (on), or
        any (off). Raises ArtifactError where the tokenizer does not record them."""
        device = self.obs_normalizer.mean.device
        self.allowed_codes = self.tokenizer.seen_combinations().to(device) if on else None

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """GPT features (B, h, C) for observation windows (B, h, O) in environment units."""
        return self.gpt(self.obs_normalizer(obs))

    def last_features(self, obs: torch.Tensor) -> torch.Tensor:
        """GPT features (B, C) at the last position of observation windows (B, h, O)."""
        return self.gpt.last_features(self.obs_normalizer(obs))

    def fixed_targets(self, chunks: torch.Tensor) -> dict[str, torch.Tensor]:
        """The frozen tokenizer's codes (N, N_q) of target chunks (N, n, A)."""
        return {"codes": self.tokenizer.encode(chunks)}

    def loss(
        self, obs: torch.Tensor, chunks: torch.Tensor, codes: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Loss for windows obs (B, g + h, O) and each observation position's action chunk
        (B, h, n, A); `codes` (B, h, N_q): those chunks' codes where already known
        (`fixed_targets`). The g goal positions predict nothing."""
        feats = self.features(obs)[:, -chunks.shape[1] :].flatten(0, 1)  # (B*h, C)
        target_chunks = chunks.flatten(0, 1)  # (B*h, n, A)
        tok = self.tokenizer
        codes = tok.encode(target_chunks) if codes is None else codes.flatten(0, 1)
        logits = self.code_heads.logits(feats, codes)
        code_losses = [
            focal_loss(lg, codes[:, i], self.cfg.focal_gamma) for i, lg in enumerate(logits)
        ]
        loss = self.cfg.primary_weight * code_losses[0]
        loss = loss + self.cfg.beta * sum(code_losses[1:], torch.zeros(()))
        metrics = {f"code{i}_focal": float(v.detach()) for i, v in enumerate(code_losses)}
        with torch.no_grad():
            metrics["code0_acc"] = float((logits[0].argmax(-1) == codes[:, 0]).float().mean())
            decoded = self._decode_frozen(codes)  # normalised flat chunks from the true codes
        target = tok.normalizer(target_chunks).flatten(1)
        if self.offset_head is not None:
            offset_codes = codes if self.cfg.offset_codes == "true" else self._sample(feats, logits)
            with torch.no_grad():
                base = decoded if offset_codes is codes else self._decode_frozen(offset_codes)
            offset = self.offset_head(feats, offset_codes)
            offset_loss = F.l1_loss(base + offset, target)
            loss = loss + self.cfg.offset_weight * offset_loss
            metrics["offset_l1"] = float(offset_loss.detach())
        metrics["vq_l1"] = float(F.l1_loss(decoded, target))
        metrics["loss"] = float(loss.detach())
        return loss, metrics

    @torch.no_grad()
    def _decode_frozen(self, codes: torch.Tensor) -> torch.Tensor:
        """tok.decode(codes), looked up in the decoded chunks of every code combination where
        there are fewer combinations than rows: the tokenizer is frozen, so the table is
        computed once instead of a decoder pass over every row at every step."""
        tok = self.tokenizer
        k = tok.cfg.codebook_size
        if k**tok.cfg.layers > codes.shape[0]:
            return tok.decode(codes)
        table = self.__dict__.get("_decoded")
        weight = tok.decoder_weight()
        if table is None or (table.device, table.dtype) != (weight.device, weight.dtype):
            # Kept out of the state dict (it is the tokenizer's, derived) and off autograd.
            table = self.__dict__["_decoded"] = tok.decoded_table()
        return table[combination_index(codes, k)]

    @torch.no_grad()
    def _sample(self, feats: torch.Tensor, logits: list[torch.Tensor]) -> torch.Tensor:
        """Codes drawn at temperature 1 as at inference, from the global torch generator (its
        state is checkpointed, so resumed training draws the same codes)."""
        if self.cfg.autoregressive:
            return self.code_heads.sample(feats, 1.0, None)
        probs = [F.softmax(lg, dim=-1) for lg in logits]
        return torch.stack([torch.multinomial(p, 1).squeeze(1) for p in probs], dim=1)

    @torch.no_grad()
    def predict(
        self,
        obs: torch.Tensor,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        uniforms: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Action chunks (B, n, A) in environment units and their codes (B, N_q), from the
        last position of observation windows (B, h, O); see CodeHeads.sample for `uniforms`."""
        feats = self.last_features(obs)
        allowed = None if self.allowed_codes is None else self.allowed_codes.to(feats.device)
        codes = self.code_heads.sample(feats, temperature, generator, uniforms, allowed)
        return self._chunks_of(feats, codes), codes

    def _chunks_of(self, feats: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        flat = self.tokenizer.decode(codes)
        if self.offset_head is not None:
            flat = flat + self.offset_head(feats, codes)
        return self.tokenizer.to_actions(flat)

    def sampling_graph(self) -> nn.Module:
        """`predict` with uniforms as one module `(obs, uniforms, temperature) -> (chunks,
        codes)` whose control flow does not depend on the data, so `Policy` can trace it."""
        return sampling_module(self)
