"""Residual vector quantisation with codebooks updated by exponential moving averages.

Each layer quantises what the previous layers left over; the quantised vector is the sum
of the chosen codewords. Codebooks are not trained by gradients: each keeps EMA counts and
sums of the inputs assigned to its codes (van den Oord et al.'s VQ-VAE-2 update), can be
initialised by k-means on its first batch, and re-seeds codes that fall out of use.

In a distributed training every process sees its own batch: the k-means and the re-seeding
draw from all processes' rows and the EMA sums are summed over them, so every process
holds the codebooks one process would with their batches together.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.distributed import all_reduce_sum_, gather_rows
from vqbet_cli.models.kmeans import kmeans

# Lloyd iterations at most of a codebook's k-means initialisation.
KMEANS_ITERS = 20


class EMACodebook(nn.Module):
    """One codebook of K codewords of dimension D."""

    def __init__(
        self,
        codebook_size: int,
        dim: int,
        decay: float = 0.8,
        eps: float = 1e-5,
        kmeans_init: bool = True,
        dead_code_threshold: float = 1e-3,
    ) -> None:
        super().__init__()
        self.codebook_size, self.dim = codebook_size, dim
        self.decay, self.eps = decay, eps
        self.dead_code_threshold = dead_code_threshold
        embed = torch.randn(codebook_size, dim) * (0.0 if kmeans_init else 1.0)
        self.register_buffer("embed", embed)
        self.register_buffer("embed_avg", embed.clone())
        self.register_buffer("cluster_size", torch.ones(codebook_size))
        self.register_buffer("initialised", torch.tensor(not kmeans_init))

    def distances(self, x: torch.Tensor) -> torch.Tensor:
        """Squared distances (N, K) from each input row to each codeword."""
        return (
            x.pow(2).sum(1, keepdim=True)
            - 2 * x @ self.embed.t()
            + self.embed.pow(2).sum(1)[None, :]
        )

    def assign(self, x: torch.Tensor) -> torch.Tensor:
        return self.distances(x).argmin(dim=1)

    def lookup(self, codes: torch.Tensor) -> torch.Tensor:
        return F.embedding(codes, self.embed)

    @torch.no_grad()
    def init_from(self, x: torch.Tensor, generator: torch.Generator | None = None) -> None:
        centroids = kmeans(gather_rows(x), self.codebook_size, KMEANS_ITERS, generator)
        self.embed.copy_(centroids)
        self.embed_avg.copy_(centroids)
        self.cluster_size.fill_(1.0)
        self.initialised.fill_(True)

    @torch.no_grad()
    def ema_update(
        self, x: torch.Tensor, codes: torch.Tensor, generator: torch.Generator | None = None
    ) -> None:
        """Move each used codeword toward the mean of its assigned inputs; re-seed dead codes."""
        onehot = F.one_hot(codes, self.codebook_size).to(x.dtype)  # (N, K)
        counts = all_reduce_sum_(onehot.sum(0))
        sums = all_reduce_sum_(onehot.t() @ x)  # (K, D)
        self.cluster_size.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        self.embed_avg.mul_(self.decay).add_(sums, alpha=1 - self.decay)
        # Laplace smoothing keeps rarely used codes from dividing by ~0.
        total = self.cluster_size.sum()
        smoothed = (self.cluster_size + self.eps) / (total + self.codebook_size * self.eps) * total
        self.embed.copy_(self.embed_avg / smoothed[:, None])
        self.reseed_dead(x, generator)

    @torch.no_grad()
    def reseed_dead(self, x: torch.Tensor, generator: torch.Generator | None = None) -> int:
        dead = self.cluster_size < self.dead_code_threshold
        n_dead = int(dead.sum())
        if n_dead == 0 or x.shape[0] == 0:
            return 0
        x = gather_rows(x)
        pick = torch.randint(0, x.shape[0], (n_dead,), generator=generator, device="cpu")
        fresh = x[pick.to(x.device)]
        self.embed[dead] = fresh
        self.embed_avg[dead] = fresh
        self.cluster_size[dead] = 1.0
        return n_dead


class ResidualVQ(nn.Module):
    """N_q codebooks applied in turn to the residual; `layers=1` is plain VQ."""

    def __init__(
        self,
        layers: int,
        codebook_size: int,
        dim: int,
        decay: float = 0.8,
        kmeans_init: bool = True,
        dead_code_threshold: float = 1e-3,
    ) -> None:
        super().__init__()
        self.codebooks = nn.ModuleList(
            EMACodebook(
                codebook_size,
                dim,
                decay,
                kmeans_init=kmeans_init,
                dead_code_threshold=dead_code_threshold,
            )
            for _ in range(layers)
        )

    @property
    def layers(self) -> int:
        return len(self.codebooks)

    @property
    def codebook_size(self) -> int:
        return self.codebooks[0].codebook_size

    def forward(
        self, x: torch.Tensor, update: bool | None = None, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Quantise x (N, D) -> (straight-through z_q, codes (N, N_q), commitment loss)."""
        update = self.training if update is None else update
        residual = x
        quantised = torch.zeros_like(x)
        codes, commitment = [], x.new_zeros(())
        for book in self.codebooks:
            if update and not bool(book.initialised):
                book.init_from(residual.detach(), generator)
            code = book.assign(residual.detach())
            chosen = book.lookup(code)
            # Commitment: the encoder's residual is pulled toward its (fixed) codeword.
            commitment = commitment + F.mse_loss(residual, chosen.detach())
            if update:
                book.ema_update(residual.detach(), code, generator)
            quantised = quantised + chosen
            residual = residual - chosen.detach()
            codes.append(code)
        # Straight-through estimator: forward the quantised vector, backward the identity.
        z_q = x + (quantised - x).detach()
        return z_q, torch.stack(codes, dim=1), commitment

    def decode_codes(self, codes: torch.Tensor) -> torch.Tensor:
        """Sum of the codewords chosen in each layer: codes (..., N_q) -> (..., D)."""
        return sum(book.lookup(codes[..., i]) for i, book in enumerate(self.codebooks))

    def codewords(self) -> torch.Tensor:
        """All codebooks as one tensor (N_q, K, D)."""
        return torch.stack([book.embed for book in self.codebooks])
