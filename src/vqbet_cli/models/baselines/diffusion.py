"""Diffusion Policy (Chi et al. 2023): denoise an action chunk conditioned on the obs window.

Two noise predictors: "conv", a 1D temporal convolution U-Net whose residual blocks are
FiLM-modulated by the diffusion step and the flattened observation window, and
"transformer", a small transformer decoder over the noisy action tokens that cross-attends
to one token for the diffusion step and one per observation. Both use group or layer norm
only, so a row's prediction never depends on the rest of its batch.

Sampling: the Gaussian noise of a prediction comes from per-row uniforms through the
inverse normal CDF (see `DiffusionPolicy.predict`), the same contract as VQ-BeT's codes.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli.config import DiffusionConfig
from vqbet_cli.errors import UsageError
from vqbet_cli.models.baselines.schedulers import NoiseSchedule, make_betas
from vqbet_cli.models.interface import UniformSampling, WindowChunkModel
from vqbet_cli.models.mlp import mlp
from vqbet_cli.models.normalize import Normalizer


def timestep_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal embeddings (B, dim) of diffusion steps t (B,), in t's dtype."""
    half = dim // 2
    scale = math.log(10000) / max(half - 1, 1)
    freqs = torch.exp(-scale * torch.arange(half, device=t.device, dtype=t.dtype))
    angles = t[:, None] * freqs[None]
    emb = torch.cat([angles.sin(), angles.cos()], dim=-1)
    return F.pad(emb, (0, dim - 2 * half))


def normals_from_uniforms(uniforms: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Standard normals from uniforms in [0, 1) by the inverse normal CDF, in `like`'s dtype
    and device: each row's noise from its own numbers."""
    u = uniforms.to(like.device, like.dtype)
    eps = torch.finfo(u.dtype).eps  # keeps ndtri finite
    return torch.special.ndtri(u.clamp(eps, 1 - eps))


class StepEncoder(nn.Module):
    """Diffusion step -> a learned vector (sinusoidal features, then an MLP)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim
        self.mlp = mlp([dim, 4 * dim, dim], nn.Mish)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(timestep_embedding(t, self.dim))


class ConvBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish, keeping the length."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int) -> None:
        super().__init__(
            nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2),
            nn.GroupNorm(groups, c_out),
            nn.Mish(),
        )


class FiLMResBlock(nn.Module):
    """Two conv blocks; the condition scales and shifts the first one's channels (FiLM)."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.conv1 = ConvBlock(c_in, c_out, kernel, groups)
        self.conv2 = ConvBlock(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(cond)[..., None].chunk(2, dim=1)
        h = self.conv1(x) * (1 + scale) + shift
        return self.conv2(h) + self.skip(x)


class ConvUNet(nn.Module):
    """Chi et al.'s temporal U-Net with `levels` resolutions of `hidden` channels."""

    def __init__(self, cfg: DiffusionConfig, action_dim: int, obs_dim: int, tokens: int) -> None:
        super().__init__()
        c, k, g = cfg.hidden, cfg.kernel, cfg.groups
        self.step = StepEncoder(c)
        cond = c + tokens * obs_dim
        self.stride = 2 ** (cfg.levels - 1)
        self.down = nn.ModuleList()
        for level in range(cfg.levels):
            c_in = action_dim if level == 0 else c
            last = level == cfg.levels - 1
            self.down.append(
                nn.ModuleList(
                    [
                        FiLMResBlock(c_in, c, cond, k, g),
                        FiLMResBlock(c, c, cond, k, g),
                        nn.Identity() if last else nn.Conv1d(c, c, 3, stride=2, padding=1),
                    ]
                )
            )
        self.mid = nn.ModuleList([FiLMResBlock(c, c, cond, k, g) for _ in range(2)])
        self.up = nn.ModuleList(
            nn.ModuleList(
                [
                    FiLMResBlock(2 * c, c, cond, k, g),
                    FiLMResBlock(c, c, cond, k, g),
                    nn.ConvTranspose1d(c, c, 4, stride=2, padding=1),
                ]
            )
            for _ in range(cfg.levels - 1)
        )
        self.out = nn.Sequential(ConvBlock(c, c, k, g), nn.Conv1d(c, action_dim, 1))

    def forward(self, x: torch.Tensor, t: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Predicted noise (B, n, A) for noisy chunks x (B, n, A) at steps t (B,), given
        normalised observation windows (B, h, O)."""
        n = x.shape[1]
        cond = torch.cat([self.step(t), obs.flatten(1)], dim=-1)
        # Pad the chunk to a multiple of the total downsampling, crop at the end.
        h = F.pad(x.transpose(1, 2), (0, -n % self.stride))
        skips = []
        for block1, block2, downsample in self.down:
            h = block2(block1(h, cond), cond)
            skips.append(h)
            h = downsample(h)
        for block in self.mid:
            h = block(h, cond)
        skips.pop()  # the lowest level's skip is h itself
        for block1, block2, upsample in self.up:
            h = upsample(h)
            h = block2(block1(torch.cat([h, skips.pop()], dim=1), cond), cond)
        return self.out(h)[..., :n].transpose(1, 2)


class TransformerDenoiser(nn.Module):
    """Action tokens (self-attention) cross-attending to [step token, obs tokens]."""

    def __init__(self, cfg: DiffusionConfig, action_dim: int, obs_dim: int, tokens: int) -> None:
        super().__init__()
        d = cfg.hidden
        self.step = StepEncoder(d)
        self.action_in = nn.Linear(action_dim, d)
        self.obs_in = nn.Linear(obs_dim, d)
        self.action_pos = nn.Parameter(torch.zeros(1, cfg.chunk, d))
        self.cond_pos = nn.Parameter(torch.zeros(1, 1 + tokens, d))
        nn.init.normal_(self.action_pos, std=0.02)
        nn.init.normal_(self.cond_pos, std=0.02)
        self.cond_mlp = mlp([d, 4 * d, d], nn.Mish)
        layer = nn.TransformerDecoderLayer(
            d, cfg.n_head, 4 * d, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.n_layer)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, action_dim)

    def forward(self, x: torch.Tensor, t: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Predicted noise (B, n, A); same arguments as ConvUNet.forward."""
        cond = torch.cat([self.step(t)[:, None], self.obs_in(obs)], dim=1) + self.cond_pos
        memory = self.cond_mlp(cond)
        tokens = self.action_in(x) + self.action_pos
        return self.head(self.norm(self.decoder(tokens, memory)))


class DiffusionPolicy(WindowChunkModel):
    """Diffusion Policy with the policy-model interface `Policy` runs (see VQBeT)."""

    def __init__(
        self, cfg: DiffusionConfig, obs_dim: int, action_dim: int, goal_window: int = 0
    ) -> None:
        super().__init__()
        cfg.validate()
        self.cfg, self.obs_dim, self.action_dim = cfg, obs_dim, action_dim
        # Goal-conditioned: the goal's observations condition the denoiser with the window's.
        self.goal_window = goal_window
        self.obs_normalizer = Normalizer(obs_dim)
        self.action_normalizer = Normalizer(action_dim)
        net = ConvUNet if cfg.backbone == "conv" else TransformerDenoiser
        self.net = net(cfg, action_dim, obs_dim, self.tokens)
        betas = make_betas(cfg.beta_schedule, cfg.train_steps, cfg.beta_start, cfg.beta_end)
        self.schedule = NoiseSchedule(betas, cfg.clip_sample)

    @property
    def denoising_steps(self) -> int:
        """Network evaluations per prediction."""
        return len(self.schedule.timesteps(self.cfg.scheduler, self.cfg.inference_steps))

    @property
    def default_execution(self) -> tuple[str, int]:
        """Receding horizon, executing the first half of each predicted chunk open loop
        (Chi et al. execute 8 of 16). Averaging the overlapping chunks of closed-loop
        prediction, VQ-BeT's default, mixes independently sampled modes: on BlockPush it
        left a trained Diffusion-T at p1 0.15 where receding horizon 4 reached 0.8."""
        return "receding", max(1, self.chunk // 2)

    @property
    def random_numbers(self) -> int:
        """Uniforms one prediction of one row consumes: the initial noise, plus DDPM's
        per-step noise (one block per step; the last step's block is drawn but unused)."""
        block = self.cfg.chunk * self.action_dim
        return block if self.cfg.scheduler == "ddim" else (self.denoising_steps + 1) * block

    def loss(
        self, obs: torch.Tensor, chunks: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Noise-prediction MSE at a random step for windows obs (B, h, O) and each
        position's chunk (B, h, n, A); only the last position's chunk is denoised."""
        x0 = self.action_normalizer(chunks[:, -1])
        cond = self.obs_normalizer(obs)
        t = torch.randint(0, self.cfg.train_steps, (x0.shape[0],), device=x0.device)
        noise = torch.randn_like(x0)
        noisy = self.schedule.add_noise(x0, noise, t)
        mse = F.mse_loss(self.net(noisy, t.to(x0.dtype), cond), noise)
        value = float(mse.detach())
        return mse, {"loss": value, "mse": value}

    def _noise(
        self,
        like: torch.Tensor,
        blocks: int,
        generator: torch.Generator | None,
        uniforms: torch.Tensor | None,
    ) -> torch.Tensor:
        """Standard normals (blocks, B, n, A): from the uniforms via the inverse normal CDF,
        else from the generator."""
        batch = like.shape[0]
        shape = (batch, blocks, self.cfg.chunk, self.action_dim)
        if uniforms is None:
            z = torch.randn(shape, generator=generator, device=like.device, dtype=like.dtype)
        else:
            if uniforms.shape != (batch, self.random_numbers):
                raise UsageError(
                    f"expected uniforms of shape ({batch}, {self.random_numbers}),"
                    f" got {tuple(uniforms.shape)}"
                )
            z = normals_from_uniforms(uniforms, like)[:, : math.prod(shape[1:])]
            z = z.reshape(-1, *shape[1:])  # -1: a traced graph takes any batch
        return z.transpose(0, 1)

    @torch.no_grad()
    def predict(
        self,
        obs: torch.Tensor,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        uniforms: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Action chunks (B, n, A) in environment units for observation windows (B, h, O),
        and an empty (B, 0) code tensor (this model has no codes).

        `uniforms` (B, random_numbers) in [0, 1): row i's noise is the inverse normal CDF of
        row i's numbers (first chunk*A the initial noise, then one block per DDPM step), so
        a row's result depends only on its own numbers. Without them, noise comes from
        `generator` (or torch's global one). `temperature` scales all noise: 1 is the
        trained distribution, 0 denoises from zero noise (deterministic, uniforms ignored).
        """
        cond = self.obs_normalizer(obs)
        cfg, schedule = self.cfg, self.schedule
        steps = schedule.timesteps(cfg.scheduler, cfg.inference_steps)
        blocks = 1 if cfg.scheduler == "ddim" else len(steps) + 1
        noise = self._noise(obs, blocks, generator, uniforms) * temperature
        x = noise[0]
        for i, t in enumerate(steps):
            t_batch = torch.full((obs.shape[0],), t, device=obs.device, dtype=obs.dtype)
            eps = self.net(x, t_batch, cond)
            if cfg.scheduler == "ddim":
                t_prev = steps[i + 1] if i + 1 < len(steps) else -1
                x = schedule.ddim_step(eps, t, t_prev, x)
            else:
                x = schedule.ddpm_step(eps, t, x, noise[i + 1])
        codes = torch.zeros_like(x[:, 0, :0], dtype=torch.long)  # (B, 0), any traced B
        return self.action_normalizer.inverse(x), codes

    def sampling_graph(self) -> nn.Module:
        """`predict` with uniforms as a module `Policy` traces, as it does every method's."""
        return UniformSampling(self)
