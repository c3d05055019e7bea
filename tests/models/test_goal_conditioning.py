"""Goal-conditioned models: g goal tokens before the window, for every method; the
policy's commanded goals; training, artefacts and the commands that cannot take goals yet."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.models.tiny import tiny_vqbet
from tests.train.conftest import interrupt_after_checkpoint, make_store
from vqbet_cli.artifacts.files import load_tensors
from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.artifacts.runs import save_run_config
from vqbet_cli.cli.runopts import build_config
from vqbet_cli.config import (
    BCConfig,
    BESOConfig,
    BeTConfig,
    DiffusionConfig,
    GoalConfig,
    ObservationConfig,
    RunConfig,
)
from vqbet_cli.errors import NotAvailableError, UsageError
from vqbet_cli.models.methods import build_model, get_method
from vqbet_cli.models.policy import Policy, SamplingConfig
from vqbet_cli.models.vqbet import VQBeT
from vqbet_cli.train.stages import train_policy

G, H, OBS = 2, 3, 5  # goal window, observation window, observation size

SMALL = {
    "bc": BCConfig(obs_window=H, chunk=2, hidden=16, layers=2, dropout=0.0),
    "bet": BeTConfig(
        obs_window=H, chunk=2, bins=4, n_layer=1, n_head=2, n_embd=16, head_hidden=16, dropout=0
    ),
    "diffusion-c": DiffusionConfig(
        obs_window=H, chunk=4, hidden=16, levels=1, groups=4, train_steps=10, inference_steps=2
    ),
    "diffusion-t": DiffusionConfig(
        obs_window=H, chunk=4, hidden=16, n_layer=1, n_head=2, train_steps=10, inference_steps=2
    ),
    "c-beso": BESOConfig(obs_window=H, chunk=4, hidden=16, n_layer=1, n_head=2),
    "cfg-beso": BESOConfig(obs_window=H, chunk=4, hidden=16, n_layer=1, n_head=2),
}


def _model(method: str) -> torch.nn.Module:
    torch.manual_seed(0)
    if method == "vqbet":
        return _vqbet_with_goal()
    m = get_method(method)
    return build_model(m, m.checked(SMALL[method]), ObservationConfig(), OBS, 2, None, None, G)


def _vqbet_with_goal() -> VQBeT:
    plain = tiny_vqbet()
    return VQBeT(plain.cfg, OBS, plain.tokenizer, goal_window=G)


@pytest.mark.parametrize("method", ["vqbet", *SMALL])
def test_every_method_reads_the_goal_before_its_window(method: str) -> None:
    model = _model(method)
    assert (model.goal_window, model.obs_window, model.tokens) == (G, H, G + H)
    gen = torch.Generator().manual_seed(1)
    obs = torch.randn(4, G + H, OBS, generator=gen)
    chunks = torch.randn(4, H, model.chunk, 2, generator=gen)  # the h positions' chunks only
    loss, metrics = model.loss(obs, chunks)
    loss.backward()
    assert torch.isfinite(loss) and metrics["loss"] > 0
    # The goal tokens change what is predicted for the same window.
    model.eval()
    uniforms = torch.full((4, model.random_numbers), 0.5, dtype=torch.float32)
    other = obs.clone()
    other[:, :G] += 3.0
    first, _ = model.predict(obs, 1.0, uniforms=uniforms)
    second, _ = model.predict(other, 1.0, uniforms=uniforms)
    assert first.shape == (4, model.chunk, 2)
    assert not torch.allclose(first, second)


def test_vqbet_goal_positions_carry_no_loss() -> None:
    """The loss is the unconditioned loss of the window's positions, their features
    computed with the goal in front: the goal positions predict nothing."""
    model = _vqbet_with_goal().eval()
    gen = torch.Generator().manual_seed(2)
    obs = torch.randn(3, G + H, OBS, generator=gen)
    chunks = torch.randn(3, H, 2, 2, generator=gen)
    torch.manual_seed(0)
    loss, _ = model.loss(obs, chunks)
    # The same loss from the window positions' features directly.
    feats = model.features(obs)[:, G:]
    model.features = lambda _obs: feats  # type: ignore[method-assign]
    torch.manual_seed(0)
    again, _ = model.loss(obs[:, G:], chunks)
    torch.testing.assert_close(loss, again)


def test_goal_conditioning_over_cameras_is_refused_in_one_line() -> None:
    observation = ObservationConfig(cameras=["img"])
    with pytest.raises(NotAvailableError, match="camera observations is not available yet"):
        build_model(get_method("bc"), SMALL["bc"], observation, 2, 2, None, None, G)
    cfg = RunConfig(observation=observation, goal=GoalConfig(window=2))
    with pytest.raises(UsageError, match="goals take state observations"):
        cfg.validate()


@pytest.mark.parametrize("window, source", [(-1, "final"), (2, "past")])
def test_goal_config_refuses_bad_values(window: int, source: str) -> None:
    with pytest.raises(UsageError):
        GoalConfig(window=window, source=source).validate()


def _policy(**sampling: object) -> Policy:
    return Policy(_vqbet_with_goal(), {"env": "pusht"}, SamplingConfig(**sampling))


def test_policy_acts_only_once_a_goal_is_commanded() -> None:
    policy = _policy()
    policy.reset(2)
    obs = np.ones((2, OBS), np.float32)
    with pytest.raises(UsageError, match="command a goal first"):
        policy.act_batch(obs)
    with pytest.raises(UsageError, match=r"expected goals of shape \(2, 2, 5\) or \(2, 5\)"):
        policy.set_goals(np.zeros((2, 3, OBS)))
    with pytest.raises(UsageError, match="NaN"):
        policy.set_goals(np.full((2, OBS), np.nan))
    policy.set_goals(np.arange(2 * OBS, dtype=np.float32).reshape(2, OBS))
    for step in range(4):
        policy.act_batch(obs * step)
    # The goal stays at the front of the history while the window slides behind it.
    goals = np.repeat(np.arange(10.0).reshape(2, 1, OBS), G, axis=1)
    np.testing.assert_array_equal(policy._history[:, :G], goals)
    np.testing.assert_array_equal(policy._history[:, -1], obs * 3)
    policy.keep_rows([1])
    np.testing.assert_array_equal(policy._history[0, :G], goals[1])
    # A reset forgets the goal.
    policy.reset(1)
    with pytest.raises(UsageError, match="command a goal first"):
        policy.act(obs[0])


def test_different_goals_give_different_actions_and_the_same_goal_the_same() -> None:
    def actions(goal: float) -> np.ndarray:
        policy = _policy(seed=0)
        policy.reset(1)
        policy.set_goals(np.full((1, G, OBS), goal, np.float32))
        return np.stack([policy.act(np.full(OBS, float(t), np.float32)) for t in range(5)])

    np.testing.assert_array_equal(actions(1.0), actions(1.0))
    assert not np.array_equal(actions(1.0), actions(-4.0))


def test_an_unconditioned_policy_takes_no_goal() -> None:
    policy = Policy(tiny_vqbet(), {}, SamplingConfig())
    policy.reset(1)
    with pytest.raises(UsageError, match="not goal-conditioned"):
        policy.set_goals(np.zeros((1, 5)))


GOAL_CONFIG = """\
method: {method}
goal: {{window: 2, source: future}}
bc: {{obs_window: 3, chunk: 2, hidden: 16, layers: 2}}
bet: {{obs_window: 3, chunk: 2, bins: 4, n_layer: 1, n_head: 2, n_embd: 16, head_hidden: 16}}
beso: {{obs_window: 3, chunk: 2, hidden: 16, n_layer: 1, n_head: 2}}
train: {{steps: 12, batch_size: 16, warmup_steps: 2, checkpoint_every: 6, log_every: 3}}
"""


def _run(tmp_path: Path, name: str, method: str) -> tuple[Path, RunConfig]:
    data = tmp_path / "demos.zarr"
    if not data.exists():
        make_store(data)
    (tmp_path / f"{name}.yaml").write_text(GOAL_CONFIG.format(method=method))
    run = tmp_path / name
    cfg = build_config(run, data, tmp_path / f"{name}.yaml", {})
    save_run_config(run, cfg)
    return run, cfg


def _goal_actions(source: Path | str, **kwargs: object) -> np.ndarray:
    policy = load_policy(source, sampling=SamplingConfig(seed=3), **kwargs)
    rng = np.random.default_rng(0)
    policy.reset(3)
    policy.set_goals(rng.normal(256, 20, (3, 2, 20)))
    return np.stack([policy.act_batch(rng.normal(256, 20, (3, 20))) for _ in range(5)])


@pytest.mark.parametrize("method", ["bc", "bet", "c-beso", "cfg-beso"])
def test_a_goal_conditioned_run_saves_loads_and_resumes_identically(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, method: str
) -> None:
    whole, cfg = _run(tmp_path, "whole", method)
    train_policy(whole, cfg)
    folder = whole / "policy"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["goal"] == {"window": 2, "source": "future"}
    assert "goal:\n  window: 2\n  source: future\n" in (folder / "config.yaml").read_text()
    # The artefact, a fresh load of it and the last checkpoint give the same actions.
    first = _goal_actions(whole)
    assert first.shape == (5, 3, 2) and np.isfinite(first).all()
    np.testing.assert_array_equal(first, _goal_actions(whole))
    np.testing.assert_array_equal(first, _goal_actions(whole, checkpoint=12))
    # Interrupted after step 6 and resumed: the same future goals drawn, the same weights.
    parts, cfg = _run(tmp_path, "parts", method)
    interrupt_after_checkpoint(monkeypatch, 6)
    with pytest.raises(KeyboardInterrupt):
        train_policy(parts, cfg)
    train_policy(parts, cfg, resume=True)
    saved = load_tensors(folder / "weights.safetensors")
    resumed = load_tensors(parts / "policy" / "weights.safetensors")
    assert all(torch.equal(saved[k], resumed[k]) for k in saved)
