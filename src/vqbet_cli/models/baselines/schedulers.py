"""DDPM and DDIM noise schedules for the Diffusion Policy baseline (epsilon prediction).

Written here rather than taken from Hugging Face diffusers, on purpose:

- every noise sample must come from the caller (per-row uniforms mapped through the inverse
  normal CDF), so an episode's actions do not depend on the other rows of its batch;
  diffusers' `DDPMScheduler.step` draws its own noise from one generator for the whole batch
  and accepts no injected noise;
- inference runs in float64; diffusers keeps `alphas_cumprod` in float32, while here the
  schedule is computed in float64 and its coefficients enter as Python floats, so the update
  runs in whatever dtype the sample has;
- the formulas are a few dozen lines, against a dependency of about 20 packages (200 MB,
  ~2 s to import).

The conventions follow diffusers (`squaredcos_cap_v2` and `linear` betas, "fixed small"
posterior variance, "leading" DDIM timestep spacing with the final alpha set to one), so
schedules and updates match theirs up to float rounding.
"""

from __future__ import annotations

import math

import torch

from vqbet_cli.config import BETA_SCHEDULES
from vqbet_cli.errors import UsageError

# diffusers' cap on squared-cosine betas: the last steps would otherwise destroy everything.
MAX_BETA = 0.999


def make_betas(
    kind: str, steps: int, beta_start: float = 1e-4, beta_end: float = 0.02
) -> torch.Tensor:
    """Betas (steps,) in float64: "linear" from beta_start to beta_end, or "squaredcos"
    (Nichol & Dhariwal's cosine schedule: alpha_bar(t) = cos^2((t + 0.008) / 1.008 * pi/2))."""
    if steps < 1:
        raise UsageError("diffusion steps must be >= 1")
    if kind == "linear":
        return torch.linspace(beta_start, beta_end, steps, dtype=torch.float64)
    if kind == "squaredcos":

        def alpha_bar(t: float) -> float:
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

        betas = [
            min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), MAX_BETA)
            for i in range(steps)
        ]
        return torch.tensor(betas, dtype=torch.float64)
    raise UsageError(f"beta schedule must be one of {', '.join(BETA_SCHEDULES)}")


class NoiseSchedule:
    """A DDPM forward process with its DDPM (ancestral) and DDIM (eta = 0) reverse updates.

    Tensors are float64 on the CPU; `add_noise` casts them to the sample's dtype and device,
    the reverse updates use Python floats, so nothing here fixes a dtype.
    """

    def __init__(self, betas: torch.Tensor, clip_sample: float = 0.0) -> None:
        self.betas = betas.to(torch.float64)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = torch.cumprod(self.alphas, dim=0)
        self.train_steps = len(self.betas)
        self.clip_sample = clip_sample  # 0 = predicted x0 is left unclipped
        # The reverse updates read the schedule as Python floats (the same float64 values):
        # a graph exporter then sees constants, not reads of a tensor.
        self._abars = self.alphas_cumprod.tolist()
        self._betas = self.betas.tolist()

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise, for per-row timesteps t (B,)."""
        abar = self.alphas_cumprod.to(x0.device, x0.dtype)[t]
        abar = abar.reshape(-1, *([1] * (x0.dim() - 1)))
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def timesteps(self, scheduler: str, inference_steps: int) -> list[int]:
        """The timesteps visited at inference, from noisiest to cleanest."""
        if scheduler == "ddpm":
            return list(range(self.train_steps - 1, -1, -1))
        ratio = self.train_steps // inference_steps
        return [i * ratio for i in range(inference_steps - 1, -1, -1)]

    def _abar(self, t: int) -> float:
        # Before the first step (t = -1) the sample is clean: alpha_bar is one.
        return self._abars[t] if t >= 0 else 1.0

    def predict_x0(self, eps: torch.Tensor, t: int, x: torch.Tensor) -> torch.Tensor:
        """The clean sample implied by x_t and the predicted noise (clipped if configured)."""
        abar = self._abar(t)
        x0 = (x - math.sqrt(1 - abar) * eps) / math.sqrt(abar)
        if self.clip_sample > 0:
            x0 = x0.clamp(-self.clip_sample, self.clip_sample)
        return x0

    def posterior(self, x0: torch.Tensor, t: int, x: torch.Tensor) -> tuple[torch.Tensor, float]:
        """Mean and variance of q(x_{t-1} | x_t, x0) (DDPM eq. 7; "fixed small" variance)."""
        abar, abar_prev = self._abar(t), self._abar(t - 1)
        beta = self._betas[t]
        mean_x0 = math.sqrt(abar_prev) * beta / (1 - abar)
        mean_xt = math.sqrt(1 - beta) * (1 - abar_prev) / (1 - abar)
        variance = max(beta * (1 - abar_prev) / (1 - abar), 1e-20)
        return mean_x0 * x0 + mean_xt * x, variance

    def ddpm_step(
        self, eps: torch.Tensor, t: int, x: torch.Tensor, noise: torch.Tensor
    ) -> torch.Tensor:
        """x_{t-1} drawn from the posterior given `noise` (standard normal, like x); the
        last step (t = 0) returns the mean and leaves `noise` unused."""
        mean, variance = self.posterior(self.predict_x0(eps, t, x), t, x)
        return mean + math.sqrt(variance) * noise if t > 0 else mean

    def ddim_step(self, eps: torch.Tensor, t: int, t_prev: int, x: torch.Tensor) -> torch.Tensor:
        """Deterministic DDIM (eta = 0) from t to t_prev (-1 = the clean sample)."""
        x0 = self.predict_x0(eps, t, x)
        abar_prev = self._abar(t_prev)
        return math.sqrt(abar_prev) * x0 + math.sqrt(1 - abar_prev) * eps
