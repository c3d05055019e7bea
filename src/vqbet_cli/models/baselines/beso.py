"""BESO (Reuss et al. 2023): goal-conditioned score-based diffusion with few sampling steps.

The action chunk is denoised over a continuous noise level sigma with Karras et al.'s
(EDM) preconditioning: the network F sees the noisy chunk scaled to unit variance and the
log noise level, and the denoiser is D(x, sigma) = c_skip x + c_out F(c_in x, sigma).
Training draws log sigma from a normal and weights the error of D by EDM's lambda(sigma).
Sampling runs a few deterministic Euler steps down Karras et al.'s schedule from sigma_max
to 0. The network is Diffusion Policy's transformer denoiser (action tokens cross-attending
to a noise-level token and the goal and observation tokens).

Classifier-free guidance (cfg-beso, `guided`): training replaces the goal's tokens by a
learnt "no goal" token on a share of the rows, so the one network is both the conditioned
and the unconditioned model; sampling mixes them, D = D_u + w (D_c - D_u).

Sampling noise comes from per-row uniforms through the inverse normal CDF, the same
contract as every method (`Policy`): a row's actions depend on its own numbers only.
"""

from __future__ import annotations

import torch
from torch import nn

from vqbet_cli.config import BESOConfig
from vqbet_cli.errors import UsageError
from vqbet_cli.models.baselines.diffusion import TransformerDenoiser, normals_from_uniforms
from vqbet_cli.models.interface import UniformSampling, WindowChunkModel
from vqbet_cli.models.normalize import Normalizer

# The network's noise-level input, 1000 * ln(sigma) / 4: EDM's c_noise on the scale of the
# diffusion steps that the sinusoidal step embedding resolves.
NOISE_SCALE = 250.0


def karras_sigmas(cfg: BESOConfig) -> list[float]:
    """The sampling noise levels (steps + 1): Karras et al.'s schedule from sigma_max down to
    sigma_min, then 0."""
    n, rho = cfg.sampling_steps, cfg.rho
    hi, lo = cfg.sigma_max ** (1 / rho), cfg.sigma_min ** (1 / rho)
    ramp = [i / (n - 1) for i in range(n)] if n > 1 else [0.0]
    return [(hi + r * (lo - hi)) ** rho for r in ramp] + [0.0]


class BESOPolicy(WindowChunkModel):
    """BESO with the policy-model interface `Policy` runs (see VQBeT)."""

    def __init__(
        self, cfg: BESOConfig, obs_dim: int, action_dim: int, goal_window: int = 0
    ) -> None:
        super().__init__()
        cfg.validate()
        self.cfg, self.obs_dim, self.action_dim = cfg, obs_dim, action_dim
        self.goal_window = goal_window
        self.obs_normalizer = Normalizer(obs_dim)
        self.action_normalizer = Normalizer(action_dim)
        self.net = TransformerDenoiser(cfg, action_dim, obs_dim, self.tokens)  # type: ignore[arg-type]
        # The goal's tokens when the goal is dropped (normalised observation units).
        self.no_goal = nn.Parameter(torch.zeros(obs_dim)) if cfg.guided else None
        self.sigmas = karras_sigmas(cfg)

    @property
    def random_numbers(self) -> int:
        """Uniforms one prediction of one row consumes: the initial noise."""
        return self.cfg.chunk * self.action_dim

    @property
    def default_execution(self) -> tuple[str, int]:
        """Receding horizon, half of each predicted chunk open loop, as Diffusion Policy."""
        return "receding", max(1, self.chunk // 2)

    def denoise(self, x: torch.Tensor, sigma: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """D(x, sigma): the clean chunk (B, n, A) estimated from noisy chunks x at noise
        levels sigma (B,), given normalised goal and observation tokens (B, T, O)."""
        sd = self.cfg.sigma_data
        s = sigma[:, None, None]
        c_skip = sd**2 / (s**2 + sd**2)
        c_out = s * sd / (s**2 + sd**2).sqrt()
        c_in = 1 / (s**2 + sd**2).sqrt()
        c_noise = NOISE_SCALE * sigma.log()
        return c_skip * x + c_out * self.net(c_in * x, c_noise, cond)

    def _without_goal(self, cond: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """`cond` with the goal's tokens replaced by the no-goal token (on `rows`, a (B,)
        mask; all rows where None)."""
        g = self.goal_window
        if self.no_goal is None or not g:
            return cond
        blank = self.no_goal.to(cond.dtype).expand(cond.shape[0], g, -1)
        if rows is None:
            return torch.cat([blank, cond[:, g:]], dim=1)
        goal = torch.where(rows[:, None, None], blank, cond[:, :g])
        return torch.cat([goal, cond[:, g:]], dim=1)

    def loss(
        self, obs: torch.Tensor, chunks: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """EDM's weighted denoising error at noise levels drawn per row, for windows obs
        (B, g + h, O) and each position's chunk (B, h, n, A); only the last one is denoised."""
        cfg = self.cfg
        x0 = self.action_normalizer(chunks[:, -1])
        cond = self.obs_normalizer(obs)
        batch = x0.shape[0]
        if self.no_goal is not None and self.goal_window:
            dropped = torch.rand(batch, device=x0.device) < cfg.goal_dropout
            cond = self._without_goal(cond, dropped)
        log_sigma = cfg.sigma_mean + cfg.sigma_std * torch.randn(batch, device=x0.device)
        sigma = log_sigma.exp().to(x0.dtype)
        noisy = x0 + sigma[:, None, None] * torch.randn_like(x0)
        weight = (sigma**2 + cfg.sigma_data**2) / (sigma * cfg.sigma_data) ** 2
        error = (self.denoise(noisy, sigma, cond) - x0).pow(2).mean(dim=(1, 2))
        loss = (weight * error).mean()
        value = float(loss.detach())
        return loss, {"loss": value, "denoise_mse": float(error.mean().detach())}

    def _guided(self, x: torch.Tensor, sigma: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """The denoiser sampling uses: conditioned, or with guidance the mix of the
        conditioned and unconditioned estimates (one batched pass for both)."""
        if self.no_goal is None or not self.goal_window:
            return self.denoise(x, sigma, cond)
        both = self.denoise(
            torch.cat([x, x]),
            torch.cat([sigma, sigma]),
            torch.cat([cond, self._without_goal(cond)]),
        )
        conditioned, unconditioned = both.chunk(2)
        return unconditioned + self.cfg.guidance * (conditioned - unconditioned)

    @torch.no_grad()
    def predict(
        self,
        obs: torch.Tensor,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        uniforms: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Action chunks (B, n, A) in environment units for windows (B, g + h, O), and an
        empty (B, 0) code tensor. `uniforms` (B, n*A) in [0, 1) give a row's initial noise
        (inverse normal CDF); without them, `generator` does. `temperature` scales that
        noise: 0 denoises from zero noise (deterministic)."""
        cond = self.obs_normalizer(obs)
        shape = (obs.shape[0], self.cfg.chunk, self.action_dim)
        if uniforms is None:
            z = torch.randn(shape, generator=generator, device=obs.device, dtype=obs.dtype)
        else:
            if uniforms.shape[1:] != (self.random_numbers,):
                raise UsageError(
                    f"expected uniforms of shape (B, {self.random_numbers}),"
                    f" got {tuple(uniforms.shape)}"
                )
            z = normals_from_uniforms(uniforms, obs).reshape(-1, *shape[1:])
        x = z * (self.sigmas[0] * temperature)
        ones = torch.ones_like(x[:, 0, 0])  # (B,), any traced batch
        for sigma, following in zip(self.sigmas[:-1], self.sigmas[1:], strict=True):
            denoised = self._guided(x, ones * sigma, cond)
            # An Euler step of the probability-flow ODE, dx/dsigma = (x - D) / sigma.
            x = denoised + (following / sigma) * (x - denoised)
        codes = torch.zeros_like(x[:, 0, :0], dtype=torch.long)
        return self.action_normalizer.inverse(x), codes

    def sampling_graph(self) -> nn.Module:
        """`predict` with uniforms as a module `Policy` traces, as it does every method's."""
        return UniformSampling(self)
