"""Diffusion Policy baseline: its schedules against closed forms, training, sampling rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tests.models.graph_check import graph_and_eager_actions
from vqbet_cli.config import DiffusionConfig
from vqbet_cli.errors import UsageError
from vqbet_cli.models.baselines.diffusion import DiffusionPolicy
from vqbet_cli.models.baselines.schedulers import NoiseSchedule, make_betas
from vqbet_cli.models.normalize import Normalizer

OBS_DIM, ACTION_DIM = 5, 2
BACKBONES = ["conv", "transformer"]


@pytest.fixture(autouse=True)
def _one_thread() -> object:
    """Small convolutions run far slower when threads compete for a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _cfg(backbone: str = "conv", **overrides: object) -> DiffusionConfig:
    small = dict(hidden=32, n_layer=2, n_head=4, train_steps=20, inference_steps=5, chunk=4)
    return DiffusionConfig(backbone=backbone, **{**small, **overrides})


def _model(backbone: str = "conv", **overrides: object) -> DiffusionPolicy:
    torch.manual_seed(0)
    return DiffusionPolicy(_cfg(backbone, **overrides), OBS_DIM, ACTION_DIM)


def _eval64(model: DiffusionPolicy) -> DiffusionPolicy:
    return model.eval().to(torch.float64)


def _obs(batch: int, window: int = 2, seed: int = 1) -> torch.Tensor:
    return torch.randn(batch, window, OBS_DIM, generator=torch.Generator().manual_seed(seed))


def _uniforms(model: DiffusionPolicy, batch: int, seed: int = 2) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    return torch.as_tensor(rng.random((batch, model.random_numbers)))


# --- schedules ---------------------------------------------------------------------------


def test_linear_alphas_cumprod_is_the_product_of_one_minus_betas() -> None:
    schedule = NoiseSchedule(make_betas("linear", 50, 1e-4, 0.02))
    expected = np.cumprod(1 - np.linspace(1e-4, 0.02, 50))
    np.testing.assert_allclose(schedule.alphas_cumprod.numpy(), expected, rtol=1e-12)


def test_squaredcos_alphas_cumprod_follows_the_cosine_formula() -> None:
    steps = 100
    schedule = NoiseSchedule(make_betas("squaredcos", steps))

    def f(t: float) -> float:
        return math.cos((t / steps + 0.008) / 1.008 * math.pi / 2) ** 2

    # The cap on beta only binds at the very last step.
    expected = [f(t + 1) / f(0) for t in range(steps - 1)]
    np.testing.assert_allclose(schedule.alphas_cumprod[:-1].numpy(), expected, rtol=1e-10)
    assert float(schedule.betas.max()) <= 0.999


@pytest.mark.parametrize("inference_steps", [100, 10])
def test_ddim_with_the_true_noise_recovers_x0_exactly(inference_steps: int) -> None:
    schedule = NoiseSchedule(make_betas("squaredcos", 100))
    gen = torch.Generator().manual_seed(0)
    x0 = torch.randn(3, 4, 2, generator=gen, dtype=torch.float64)
    eps = torch.randn(3, 4, 2, generator=gen, dtype=torch.float64)
    steps = schedule.timesteps("ddim", inference_steps)
    x = schedule.add_noise(x0, eps, torch.full((3,), steps[0]))
    for i, t in enumerate(steps):
        x = schedule.ddim_step(eps, t, steps[i + 1] if i + 1 < len(steps) else -1, x)
    torch.testing.assert_close(x, x0, atol=1e-10, rtol=0)


@pytest.mark.parametrize("t", [99, 40, 1])
def test_ddpm_step_mean_and_variance_match_the_posterior(t: int) -> None:
    schedule = NoiseSchedule(make_betas("linear", 100))
    gen = torch.Generator().manual_seed(3)
    x, eps, z = (torch.randn(2, 4, 2, generator=gen, dtype=torch.float64) for _ in range(3))
    beta, abar = float(schedule.betas[t]), float(schedule.alphas_cumprod[t])
    abar_prev = float(schedule.alphas_cumprod[t - 1])
    # DDPM eq. 11: mu = (x_t - beta / sqrt(1 - abar) * eps) / sqrt(alpha).
    mean = (x - beta / math.sqrt(1 - abar) * eps) / math.sqrt(1 - beta)
    torch.testing.assert_close(schedule.ddpm_step(eps, t, x, torch.zeros_like(z)), mean)
    sigma = math.sqrt(beta * (1 - abar_prev) / (1 - abar))
    torch.testing.assert_close(schedule.ddpm_step(eps, t, x, z), mean + sigma * z)


def test_schedule_matches_diffusers_when_installed() -> None:
    diffusers = pytest.importorskip("diffusers")
    ours = NoiseSchedule(make_betas("squaredcos", 100), clip_sample=1.0)
    ddim = diffusers.DDIMScheduler(
        num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=True
    )
    ddim.set_timesteps(10)
    assert ours.timesteps("ddim", 10) == ddim.timesteps.tolist()
    gen = torch.Generator().manual_seed(0)
    x, eps = torch.randn(2, 4, 2, generator=gen), torch.randn(2, 4, 2, generator=gen)
    expected = ddim.step(eps, 50, x).prev_sample
    torch.testing.assert_close(ours.ddim_step(eps, 50, 40, x), expected, atol=1e-5, rtol=0)


# --- training and prediction -------------------------------------------------------------


@pytest.mark.parametrize("backbone", BACKBONES)
def test_overfits_a_constant_target_and_predicts_in_env_units(backbone: str) -> None:
    model = _model(backbone)
    gen = torch.Generator().manual_seed(0)
    obs = 10 + 3 * torch.randn(64, 2, OBS_DIM, generator=gen)
    spread = 300 + 50 * torch.randn(1000, ACTION_DIM, generator=gen)
    model.obs_normalizer = Normalizer.fit(obs.numpy())
    model.action_normalizer = Normalizer.fit(spread.numpy())
    target = torch.tensor([320.0, 270.0])
    chunks = target.expand(64, 2, model.chunk, ACTION_DIM).clone()
    opt = torch.optim.AdamW(model.parameters(), lr=5e-3)
    losses = []
    for _ in range(150):
        loss, metrics = model.loss(obs, chunks)
        opt.zero_grad()
        loss.backward()
        opt.step()
        assert math.isfinite(metrics["loss"]) and metrics["mse"] == metrics["loss"]
        losses.append(metrics["loss"])
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:10])
    actions, codes = model.eval().predict(obs[:8], generator=torch.Generator().manual_seed(0))
    assert actions.shape == (8, model.chunk, ACTION_DIM)
    assert codes.shape == (8, 0) and codes.dtype == torch.long
    # Denormalised to env units: near the target, nowhere near the normalised scale (~0.4).
    error = (actions - target).abs()
    assert error.mean() < 15
    assert ((actions > 100) & (actions < 500)).all()


@pytest.mark.parametrize("backbone", BACKBONES)
@pytest.mark.parametrize("scheduler", ["ddim", "ddpm"])
def test_a_row_does_not_depend_on_its_batch(backbone: str, scheduler: str) -> None:
    model = _eval64(_model(backbone, scheduler=scheduler))
    obs, uniforms = _obs(4).double(), _uniforms(model, 4)
    together, _ = model.predict(obs, uniforms=uniforms)
    for i in range(4):
        alone, _ = model.predict(obs[i : i + 1], uniforms=uniforms[i : i + 1])
        assert torch.allclose(alone[0], together[i], atol=1e-9, rtol=0)


@pytest.mark.parametrize("backbone", BACKBONES)
def test_uniforms_decide_the_sample_and_temperature_zero_ignores_them(backbone: str) -> None:
    model = _eval64(_model(backbone, scheduler="ddpm", clip_sample=0.0))
    obs = _obs(3).double()
    first, second = _uniforms(model, 3, seed=5), _uniforms(model, 3, seed=6)
    a, _ = model.predict(obs, uniforms=first)
    torch.testing.assert_close(model.predict(obs, uniforms=first.clone())[0], a, atol=0, rtol=0)
    b, _ = model.predict(obs, uniforms=second)
    assert ((a - b).abs().amax(dim=(1, 2)) > 1e-3).all()  # every row moves
    cold_a, _ = model.predict(obs, temperature=0.0, uniforms=first)
    cold_b, _ = model.predict(obs, temperature=0.0, uniforms=second)
    torch.testing.assert_close(cold_a, cold_b, atol=0, rtol=0)
    # Zero noise is what uniforms of one half give (the median of the normal).
    half = torch.full_like(first, 0.5)
    torch.testing.assert_close(model.predict(obs, uniforms=half)[0], cold_a)


def test_extreme_uniforms_stay_finite() -> None:
    model = _eval64(_model())
    uniforms = torch.zeros(2, model.random_numbers, dtype=torch.float64)
    uniforms[1] = 1.0
    actions, _ = model.predict(_obs(2).double(), uniforms=uniforms)
    assert torch.isfinite(actions).all()


def test_random_numbers_follow_the_scheduler() -> None:
    block = 4 * ACTION_DIM
    assert _model(scheduler="ddim").random_numbers == block
    ddpm = _model(scheduler="ddpm", train_steps=20)
    assert ddpm.random_numbers == (20 + 1) * block and ddpm.denoising_steps == 20
    assert _model(scheduler="ddim", inference_steps=5).denoising_steps == 5
    with pytest.raises(UsageError, match="uniforms"):
        ddpm.predict(_obs(2), uniforms=torch.rand(2, block))


@pytest.mark.parametrize("backbone", BACKBONES)
def test_float64_conversion_and_odd_chunks(backbone: str) -> None:
    model = _model(backbone, chunk=5, obs_window=3)
    assert model.inference_modules() == []
    assert (model.obs_dim, model.action_dim, model.obs_window) == (OBS_DIM, ACTION_DIM, 3)
    model = _eval64(model)
    obs = _obs(2, window=3).double()
    actions, _ = model.predict(obs, generator=torch.Generator().manual_seed(0))
    assert actions.shape == (2, 5, ACTION_DIM) and actions.dtype == torch.float64
    loss, _ = model.train().loss(obs, torch.randn(2, 3, 5, ACTION_DIM, dtype=torch.float64))
    assert loss.dtype == torch.float64 and torch.isfinite(loss)


def test_runs_inside_the_policy_wrapper() -> None:
    from vqbet_cli.models.policy import Policy, SamplingConfig

    policy = Policy(_model("conv"), {}, SamplingConfig(seed=3), dtype="float64")
    policy.reset(2, keys=[7, 8])
    obs = np.random.default_rng(0).normal(size=(2, OBS_DIM)).astype(np.float32)
    first = [policy.act_batch(obs) for _ in range(3)]
    policy.reset(1, keys=[8])
    alone = [policy.act_batch(obs[1:]) for _ in range(3)]
    for together_step, alone_step in zip(first, alone, strict=True):
        np.testing.assert_allclose(together_step[1], alone_step[0], atol=1e-6)


@pytest.mark.parametrize("backbone", BACKBONES)
@pytest.mark.parametrize("scheduler", ["ddim", "ddpm"])
def test_the_policy_acts_the_same_through_its_graph_and_its_eager_modules(
    backbone: str, scheduler: str
) -> None:
    model = _model(backbone, scheduler=scheduler).eval()
    through_graph, eager, built = graph_and_eager_actions(model, OBS_DIM)
    assert built
    # float32 rounding only: the traced graph may order a sum differently (1.7e-6 seen on
    # one of 48 numbers of the conv DDPM on a 2-core AMD EPYC); a wrong graph is far off.
    np.testing.assert_allclose(through_graph, eager, rtol=1e-4, atol=1e-5)


def _predictions_in_steps(policy: object, steps: int) -> int:
    """How many times `policy` predicts over `steps` acts from one observation."""
    calls = 0
    predict = policy._predict  # type: ignore[attr-defined]

    def counting() -> np.ndarray:
        nonlocal calls
        calls += 1
        return predict()

    policy._predict = counting  # type: ignore[attr-defined]
    policy.reset(1)  # type: ignore[attr-defined]
    obs = np.zeros((1, OBS_DIM), dtype=np.float32)
    for _ in range(steps):
        policy.act_batch(obs)  # type: ignore[attr-defined]
    return calls


@pytest.mark.slow  # about 20 s
def test_executes_half_of_each_chunk_open_loop_by_default() -> None:
    from vqbet_cli.models.policy import Policy, SamplingConfig

    model = _model("conv", chunk=6)
    policy = Policy(model, {}, SamplingConfig())
    assert (policy.sampling.chunk_mode, policy.sampling.action_horizon) == ("receding", 3)
    assert _predictions_in_steps(policy, 9) == 3
    # Told otherwise, it predicts at every step (closed loop), or executes the whole chunk.
    average = Policy(model, {}, SamplingConfig(chunk_mode="average"))
    assert _predictions_in_steps(average, 9) == 9
    whole = Policy(model, {}, SamplingConfig(chunk_mode="receding", action_horizon=6))
    assert _predictions_in_steps(whole, 9) == 2


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("backbone", "unet"),
        ("scheduler", "euler"),
        ("beta_schedule", "cosine"),
        ("chunk", 0),
        ("obs_window", 0),
        ("train_steps", 0),
        ("inference_steps", 200),
        ("beta_start", 0.0),
        ("clip_sample", -1.0),
        ("dropout", 1.0),
        ("kernel", 4),
        ("hidden", 30),
    ],
)
def test_config_validation(field: str, value: object) -> None:
    cfg = DiffusionConfig(hidden=32)
    setattr(cfg, field, value)
    with pytest.raises(UsageError):
        cfg.validate()
    with pytest.raises(UsageError):
        DiffusionPolicy(cfg, OBS_DIM, ACTION_DIM)


def test_transformer_validation() -> None:
    with pytest.raises(UsageError, match="n_head"):
        DiffusionConfig(backbone="transformer", hidden=30, n_head=4).validate()
    DiffusionConfig(backbone="transformer", hidden=32, n_head=4).validate()
