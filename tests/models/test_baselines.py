"""The BC and BeT baselines: training through the CLI, overfitting, artefacts, bins."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.models.graph_check import graph_and_eager_actions
from tests.train.conftest import make_store
from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.config import BCConfig, BeTConfig, RunConfig
from vqbet_cli.data.demonstrations import load_demonstrations, policy_indices, step_windows
from vqbet_cli.errors import DataError, NotAvailableError
from vqbet_cli.models.methods import DIFFUSION_MODULE, FitData, get_method
from vqbet_cli.models.policy import Policy, SamplingConfig
from vqbet_cli.train.stages import fit_data

BASELINES_CONFIG = """\
bc: {obs_window: 3, chunk: 2, hidden: 32, layers: 2}
bet: {obs_window: 3, chunk: 2, bins: 4, n_layer: 1, n_head: 2, n_embd: 16, head_hidden: 16}
train: {steps: 20, batch_size: 16, warmup_steps: 2, checkpoint_every: 10, log_every: 5}
"""
SMALL = {
    "bc": BCConfig(obs_window=3, chunk=2, hidden=64, layers=2),
    "bet": BeTConfig(
        obs_window=3, chunk=2, bins=4, n_layer=1, n_head=2, n_embd=32, head_hidden=32, dropout=0
    ),
}


@pytest.fixture
def store(tmp_path: Path) -> Path:
    return make_store(tmp_path / "tiny.zarr")


@pytest.fixture
def config(tmp_path: Path) -> Path:
    path = tmp_path / "baselines.yaml"
    path.write_text(BASELINES_CONFIG)
    return path


def _actions(run: Path, seed: int = 0, **kwargs: object) -> np.ndarray:
    policy = load_policy(run, sampling=SamplingConfig(seed=seed), **kwargs)
    rng = np.random.default_rng(0)
    policy.reset(3)
    return np.stack([policy.act_batch(rng.normal(256, 20, (3, 20))) for _ in range(6)])


@pytest.mark.parametrize("method", ["bc", "bet"])
def test_cli_trains_saves_and_reloads_a_baseline(
    cli, tmp_path: Path, store: Path, config: Path, method: str
) -> None:
    run = tmp_path / method
    args = ["--stage", "gpt", "--data", store, "--run", run, "--config", config]
    result = cli("train", "--method", method, *args, "--device", "cpu")
    assert result.code == 0, result.stderr
    folder = run / "policy"
    assert {"weights.safetensors", "config.yaml", "metrics.json", "manifest.json"} <= {
        p.name for p in folder.iterdir()
    }
    assert not (run / "tokenizer").exists()
    assert len((folder / "log.jsonl").read_text().splitlines()) == 4
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["method"] == method and "tokenizer_hash" not in manifest
    spec = (folder / "config.yaml").read_text()
    assert spec.startswith(f"method: {method}\n{method}:\n") and "action_dim: 2" in spec
    assert "method: " + method in (run / "config.yaml").read_text()
    # Same sampling seed, same actions, across loads; checkpoints load too.
    first = _actions(run)
    np.testing.assert_array_equal(first, _actions(run))
    assert first.shape == (6, 3, 2) and np.isfinite(first).all()
    np.testing.assert_array_equal(_actions(run, checkpoint=20), first)
    assert not np.array_equal(_actions(run, checkpoint=10), first)
    policy = load_policy(run)
    assert policy.act(np.full(20, 256.0, np.float32)).shape == (2,)
    # Codes: none for BC, the drawn bin for BeT.
    assert policy.last_codes.shape == (1, {"bc": 0, "bet": 1}[method])


def _batch(store: Path, method: str) -> tuple[FitData, torch.Tensor, torch.Tensor]:
    """A tiny fixed batch of windows of one episode, and the training split's fit data."""
    demos = load_demonstrations(store)
    episodes = np.arange(demos.n_episodes)
    cfg = SMALL[method]
    windows = step_windows(demos.episode_ends, np.array([0]))[:12]
    obs_idx, act_idx = policy_indices(demos.episode_ends, windows, cfg.obs_window, cfg.chunk)
    fit = fit_data(demos, episodes, cfg.chunk)
    return fit, torch.from_numpy(demos.obs[obs_idx]), torch.from_numpy(demos.actions[act_idx])


@pytest.mark.parametrize("method", ["bc", "bet"])
def test_overfitting_a_tiny_batch_lowers_the_loss_and_acts_in_env_units(
    store: Path, method: str
) -> None:
    torch.manual_seed(0)
    fit, obs, chunks = _batch(store, method)
    model = get_method(method).build(SMALL[method], 20, 2, fit, None)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(150):
        loss, metrics = model.loss(obs, chunks)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(metrics["loss"])
    assert losses[-1] < 0.2 * losses[0]
    # At temperature 0 the overfitted policy reproduces the batch's chunks, in env units.
    policy = Policy(model.eval(), {}, SamplingConfig(temperature=0, chunk_mode="receding"))
    policy.reset(len(obs))
    action = policy.act_batch(obs[:, -1].numpy())  # a window of repeats: not the batch's
    assert action.shape == (len(obs), 2)
    low, high = fit.actions.min(0), fit.actions.max(0)
    margin = 0.1 * (high - low)
    assert ((action > low - margin) & (action < high + margin)).all()
    predicted, _ = model.predict(obs, 0.0)
    target = chunks[:, -1]
    scale = torch.from_numpy(fit.actions.std(0))
    assert ((predicted - target).abs() / scale).mean() < 0.1


def test_bet_bins_are_the_kmeans_centres_of_the_normalised_chunks(store: Path) -> None:
    fit, _, _ = _batch(store, "bet")
    model = get_method("bet").build(SMALL["bet"], 20, 2, fit, None)
    flat = model.action_normalizer(torch.from_numpy(fit.chunks)).flatten(1)
    assign = model.assign(flat)
    assert model.centres.shape == (4, 4) and len(assign.unique()) == 4
    for c in range(4):
        mean = flat[assign == c].mean(0)
        torch.testing.assert_close(model.centres[c], mean, atol=1e-5, rtol=1e-5)
    # Seeded: the same data and seed give the same bins.
    again = get_method("bet").build(SMALL["bet"], 20, 2, fit, None)
    torch.testing.assert_close(again.centres, model.centres, atol=0, rtol=0)


def test_bet_draws_its_bin_from_the_rows_uniform(store: Path) -> None:
    fit, obs, _ = _batch(store, "bet")
    model = get_method("bet").build(SMALL["bet"], 20, 2, fit, None).eval()
    low = model.predict(obs, 1.0, uniforms=torch.zeros(len(obs), 1))[1]
    high = model.predict(obs, 1.0, uniforms=torch.full((len(obs), 1), 0.999999))[1]
    assert (low[:, 0] <= high[:, 0]).all() and low.shape == (len(obs), 1)
    greedy = model.predict(obs, 0.0)[1]
    assert (greedy >= 0).all() and (greedy < 4).all()


def test_bet_sampling_graph_traced_at_one_batch_size_equals_predict_at_others(
    store: Path,
) -> None:
    from vqbet_cli.models.compiled import compile_for_inference

    fit, obs, _ = _batch(store, "bet")
    torch.manual_seed(3)
    model = get_method("bet").build(SMALL["bet"], 20, 2, fit, None).double().eval()
    with torch.no_grad():  # untrained heads pick few bins: spread the logits out
        model.bin_head[-1].bias.copy_(torch.tensor([0.0, 0.5, -0.5, 0.2]))
    obs = obs.double()
    gen = torch.Generator().manual_seed(0)
    uniforms = torch.rand(len(obs), 1, generator=gen, dtype=torch.float64)
    temperature = torch.tensor(1.5, dtype=torch.float64)
    with torch.no_grad():
        traced = compile_for_inference(model.sampling_graph(), (obs[:1], uniforms[:1], temperature))
        for rows in (1, 5, len(obs)):
            chunks, bins = traced(obs[:rows], uniforms[:rows], temperature)
            expected_chunks, expected_bins = model.predict(
                obs[:rows], 1.5, uniforms=uniforms[:rows]
            )
            assert torch.equal(bins, expected_bins)
            torch.testing.assert_close(chunks, expected_chunks, rtol=1e-12, atol=1e-12)
    assert len(expected_bins.unique()) > 1


@pytest.mark.parametrize("method", ["bc", "bet"])
def test_a_baseline_policy_acts_the_same_through_its_graph_and_its_eager_modules(
    store: Path, method: str
) -> None:
    fit, _, _ = _batch(store, method)
    model = get_method(method).build(SMALL[method], 20, 2, fit, None).eval()
    through_graph, eager, built = graph_and_eager_actions(model, 20, scale=20.0)
    assert built
    np.testing.assert_allclose(through_graph, eager, rtol=1e-5, atol=1e-6)


def test_a_missing_diffusion_module_is_a_clear_refusal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, DIFFUSION_MODULE, None)
    method = get_method("diffusion-t")
    assert not method.needs_tokenizer and method.section == "diffusion"
    with pytest.raises(NotAvailableError, match="--method diffusion-t: the diffusion policy"):
        method.config(RunConfig())
    # Its config class is the run config's section, there all the same.
    with pytest.raises(NotAvailableError, match="--method diffusion-t: the diffusion policy"):
        method.build(method.from_run(RunConfig()), 20, 2, None, None)


def test_bet_needs_as_many_training_chunks_as_bins() -> None:
    chunks = np.random.default_rng(0).normal(size=(3, 2, 2))
    fit = FitData(np.ones((3, 20)), chunks[:, 0], chunks)
    with pytest.raises(DataError, match="BeT needs at least 4 training chunks for 4 bins, got 3"):
        get_method("bet").build(SMALL["bet"], 20, 2, fit, None)
