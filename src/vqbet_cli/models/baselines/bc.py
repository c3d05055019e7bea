"""Behaviour cloning: an MLP from the flattened observation window to the action chunk."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.config import BCConfig
from vqbet_cli.models.interface import UniformSampling, WindowChunkModel
from vqbet_cli.models.mlp import mlp
from vqbet_cli.models.normalize import Normalizer


class BCPolicy(WindowChunkModel):
    """Deterministic regression of the normalised chunk (MSE); it draws no random numbers."""

    def __init__(self, cfg: BCConfig, obs_dim: int, action_dim: int, goal_window: int = 0) -> None:
        super().__init__()
        # With a goal window this is goal-conditioned BC (GCBC): the goal's observations
        # are flattened with the window's.
        self.cfg, self.obs_dim, self.goal_window = cfg, obs_dim, goal_window
        self._action_dim = action_dim
        self.obs_normalizer = Normalizer(obs_dim)
        self.action_normalizer = Normalizer(action_dim)
        hidden = [cfg.hidden] * cfg.layers
        self.net = mlp(
            [self.tokens * obs_dim, *hidden, cfg.chunk * action_dim], dropout=cfg.dropout
        )

    # The policy-model interface `Policy` runs.
    @property
    def action_dim(self) -> int:
        return self._action_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalised flat chunks (B, n*A) for observation windows (B, h, O) in env units."""
        return self.net(self.obs_normalizer(obs).flatten(1))

    def loss(
        self, obs: torch.Tensor, chunks: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """MSE to the chunk starting at the window's last step, for obs (B, h, O) and each
        position's action chunk (B, h, n, A) (only the last position's is used)."""
        target = self.action_normalizer(chunks[:, -1]).flatten(1)
        loss = F.mse_loss(self(obs), target)
        value = float(loss.detach())
        return loss, {"mse": value, "loss": value}

    @torch.no_grad()
    def predict(
        self,
        obs: torch.Tensor,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        uniforms: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Action chunks (B, n, A) in environment units and empty codes (B, 0); the sampling
        arguments are accepted for the common interface and ignored."""
        flat = self(obs)
        # Shapes from tensors, not len(): a traced graph then takes any batch size.
        chunks = self.action_normalizer.inverse(flat.view(-1, self.chunk, self.action_dim))
        return chunks, torch.zeros_like(flat[:, :0], dtype=torch.long)

    def sampling_graph(self) -> nn.Module:
        """`predict` as a module `Policy` traces, as it does every method's."""
        return UniformSampling(self)
