"""BESO: EDM preconditioning, few-step sampling, goal conditioning and classifier-free
guidance (C-BESO and CFG-BESO)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.models.graph_check import graph_and_eager_actions
from vqbet_cli.config import BESOConfig, GoalConfig, RunConfig
from vqbet_cli.errors import UsageError
from vqbet_cli.models.baselines.beso import BESOPolicy, karras_sigmas
from vqbet_cli.models.methods import get_method

OBS_DIM, ACTION_DIM, GOAL = 5, 2, 2


@pytest.fixture(autouse=True)
def _one_thread() -> object:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _model(guided: bool = False, goal: int = GOAL, **overrides: object) -> BESOPolicy:
    torch.manual_seed(0)
    small = dict(hidden=32, n_layer=2, n_head=4, chunk=4, guided=guided)
    return BESOPolicy(BESOConfig(**{**small, **overrides}), OBS_DIM, ACTION_DIM, goal)


def test_the_sampling_schedule_runs_from_sigma_max_to_zero() -> None:
    sigmas = karras_sigmas(BESOConfig(sampling_steps=3))
    assert sigmas[0] == pytest.approx(80.0) and sigmas[2] == pytest.approx(0.001)
    assert sigmas[-1] == 0.0 and len(sigmas) == 4
    assert sigmas == sorted(sigmas, reverse=True)
    assert karras_sigmas(BESOConfig(sampling_steps=1)) == [pytest.approx(80.0), 0.0]


def test_the_denoiser_keeps_clean_input_at_low_noise_and_scales_at_high() -> None:
    model = _model().eval()
    x = torch.randn(3, 4, ACTION_DIM)
    cond = torch.randn(3, GOAL + 2, OBS_DIM)
    # c_skip -> 1 and c_out -> 0 as sigma -> 0: D(x) is x.
    tiny = model.denoise(x, torch.full((3,), 1e-6), cond)
    torch.testing.assert_close(tiny, x, atol=1e-4, rtol=0)
    # At sigma_max the input is skipped almost entirely (c_skip = sd^2 / (s^2 + sd^2)).
    big = model.denoise(x, torch.full((3,), 80.0), cond)
    assert not torch.allclose(big, x, atol=0.1)


@pytest.mark.parametrize("guided", [False, True])
def test_overfits_a_fixed_chunk_and_predicts_it_in_env_units(guided: bool) -> None:
    model = _model(guided, sampling_steps=5)
    model.action_normalizer.mean.fill_(10.0)
    obs = torch.randn(16, GOAL + 2, OBS_DIM)
    target = 10.0 + torch.linspace(-1, 1, 8).view(1, 1, 4, 2).expand(16, 2, 4, 2)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(300):
        loss, metrics = model.loss(obs, target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(metrics["loss"])
    assert np.mean(losses[-20:]) < 0.2 * np.mean(losses[:20])
    model.eval()
    chunks, codes = model.predict(obs[:4], 1.0, uniforms=torch.rand(4, model.random_numbers))
    assert chunks.shape == (4, 4, 2) and codes.shape == (4, 0)
    torch.testing.assert_close(chunks, target[:4, -1], atol=0.3, rtol=0)


def test_guidance_zero_is_the_unconditioned_model_and_one_the_conditioned() -> None:
    model = _model(guided=True).eval()
    with torch.no_grad():
        model.no_goal.copy_(torch.randn(OBS_DIM))
    obs = torch.randn(3, GOAL + 2, OBS_DIM)
    uniforms = torch.rand(3, model.random_numbers, generator=torch.Generator().manual_seed(1))
    # The unconditioned model: the goal's tokens replaced by the no-goal token, unguided.
    blank = model.obs_normalizer.inverse(model.no_goal.expand(3, GOAL, -1))
    no_goal = torch.cat([blank, obs[:, GOAL:]], dim=1)
    plain = _model(guided=False)
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if k != "no_goal"})
    plain.eval()
    model.cfg.guidance = 0.0
    unguided, _ = model.predict(obs, 1.0, uniforms=uniforms)
    expected, _ = plain.predict(no_goal, 1.0, uniforms=uniforms)
    torch.testing.assert_close(unguided, expected, atol=1e-5, rtol=0)
    model.cfg.guidance = 1.0
    conditioned, _ = model.predict(obs, 1.0, uniforms=uniforms)
    torch.testing.assert_close(conditioned, plain.predict(obs, 1.0, uniforms=uniforms)[0])
    model.cfg.guidance = 2.0
    assert not torch.allclose(model.predict(obs, 1.0, uniforms=uniforms)[0], conditioned)


def test_goal_dropout_drops_the_goal_on_a_share_of_training_rows() -> None:
    model = _model(guided=True, goal_dropout=0.5)
    with torch.no_grad():
        model.no_goal.fill_(7.0)
    cond = torch.zeros(4000, GOAL + 1, OBS_DIM)
    rows = torch.rand(4000) < 0.5
    dropped = model._without_goal(cond, rows)
    assert (dropped[rows, :GOAL] == 7.0).all() and (dropped[~rows, :GOAL] == 0.0).all()
    assert (dropped[:, GOAL:] == 0.0).all()  # the window's tokens are never touched


def test_uniforms_decide_the_sample_and_temperature_zero_is_deterministic() -> None:
    model = _model().eval()
    obs = torch.randn(2, GOAL + 2, OBS_DIM)
    u = torch.rand(2, model.random_numbers, generator=torch.Generator().manual_seed(0))
    a, _ = model.predict(obs, 1.0, uniforms=u)
    torch.testing.assert_close(a, model.predict(obs, 1.0, uniforms=u)[0])
    assert not torch.allclose(a, model.predict(obs, 1.0, uniforms=torch.rand(2, 8))[0])
    zero, _ = model.predict(obs, 0.0, uniforms=u)
    torch.testing.assert_close(zero, model.predict(obs, 0.0, uniforms=torch.rand(2, 8))[0])
    # A row's sample does not depend on the others in its batch.
    one, _ = model.predict(obs[1:], 1.0, uniforms=u[1:])
    torch.testing.assert_close(one, a[1:], atol=1e-5, rtol=0)
    with pytest.raises(UsageError, match="uniforms of shape"):
        model.predict(obs, 1.0, uniforms=torch.rand(2, 3))


@pytest.mark.parametrize("guided", [False, True])
def test_the_policy_acts_the_same_through_its_graph_and_its_eager_modules(guided: bool) -> None:
    fast, eager, built = graph_and_eager_actions(_model(guided, goal=0).eval(), OBS_DIM)
    assert built
    np.testing.assert_allclose(fast, eager, atol=1e-5, rtol=0)


def test_the_method_names_set_guidance_and_cfg_beso_needs_a_goal() -> None:
    assert get_method("c-beso").from_run(RunConfig()).guided is False
    assert get_method("cfg-beso").from_run(RunConfig()).guided is True
    with pytest.raises(UsageError, match="cfg-beso trains goal-conditioned only"):
        RunConfig(method="cfg-beso").validate()
    RunConfig(method="cfg-beso", goal=GoalConfig(window=2)).validate()
    RunConfig(method="c-beso").validate()  # BESO without a goal: a plain EDM policy


@pytest.mark.parametrize(
    "field, value",
    [("hidden", 30), ("sigma_min", 100.0), ("goal_dropout", 1.0), ("guidance", -1.0)],
)
def test_config_validation(field: str, value: object) -> None:
    with pytest.raises(UsageError):
        BESOConfig(**{field: value}).validate()
