"""Token observations: the encoder masks empty object slots, standardises each token type
by its own statistics, and a token-observation run saves, loads and acts the same way."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vqbet_cli.config import TokenConfig
from vqbet_cli.envs.driving import tokens
from vqbet_cli.errors import UsageError
from vqbet_cli.models.tokens import TokenEncoder, token_layout


def _scene(rng: np.random.Generator, objects: int) -> np.ndarray:
    rows = [tokens.object_token(rng.normal(0, 10, 2), rng.normal(0, 5, 2)) for _ in range(objects)]
    history = rng.normal(size=(tokens.HISTORY_STEPS, 4))
    return tokens.observation(int(rng.integers(3)), rng.normal(size=5), history, np.array(rows))


def _encoder(layers: int = 2) -> TokenEncoder:
    torch.manual_seed(0)
    cfg = TokenConfig(layout="driving", width=32, layers=layers, heads=4)
    return TokenEncoder(cfg, token_layout(cfg)).eval()


@pytest.mark.parametrize("layers", [0, 2])
def test_empty_slots_change_nothing(layers: int) -> None:
    rng = np.random.default_rng(0)
    obs = _scene(rng, 3)
    encoder = _encoder(layers)
    junk = obs.copy()
    slots = tokens.object_slots(junk)  # a view: an empty slot's numbers, presence still 0
    slots[5, 1:] = 77.0
    with torch.no_grad():
        a, b = encoder(torch.from_numpy(obs)), encoder(torch.from_numpy(junk))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert a.shape == (encoder.output_dim,) == ((len(tokens.LAYOUT.fixed) + 1) * 32,)


def test_objects_and_the_mission_change_the_features() -> None:
    rng = np.random.default_rng(1)
    obs = _scene(rng, 2)
    moved = obs.copy()
    tokens.object_slots(moved)[0, 16] += 5.0  # the nearest object 5 m further ahead
    encoder = _encoder()
    with torch.no_grad():
        base = encoder(torch.from_numpy(obs))
        assert not torch.allclose(base, encoder(torch.from_numpy(moved)))
        other = tokens.with_mission(obs, (int(tokens.mission_of(obs)) + 1) % 3)
        assert not torch.allclose(base, encoder(torch.from_numpy(other)))


def test_no_objects_at_all_is_a_valid_scene() -> None:
    obs = _scene(np.random.default_rng(2), 0)
    with torch.no_grad():
        features = _encoder()(torch.from_numpy(np.stack([obs, obs])))
    assert torch.isfinite(features).all() and features.shape == (2, 5 * 32)


def test_fit_uses_the_present_objects_only() -> None:
    rng = np.random.default_rng(3)
    obs = np.stack([_scene(rng, int(rng.integers(0, 4))) for _ in range(50)])
    encoder = _encoder()
    encoder.fit(obs)
    slots = tokens.object_slots(obs).reshape(-1, tokens.OBJECT_WIDTH)
    present = slots[slots[:, 0] > 0.5][:, 1:]
    np.testing.assert_allclose(encoder.object_mean.numpy(), present.mean(0), rtol=1e-5, atol=1e-5)
    fixed = obs[:, : tokens.FIXED_WIDTH]
    np.testing.assert_allclose(encoder.fixed_mean.numpy(), fixed.mean(0), rtol=1e-5, atol=1e-5)


TOKEN_CONFIG = """
tokenizer: {chunk: 1, layers: 2, codebook_size: 4, latent_dim: 16, hidden_dim: 16, steps: 20,
  batch_size: 32}
policy: {obs_window: 1, n_layer: 1, n_head: 2, n_embd: 16, head_hidden: 16, dropout: 0.0,
  autoregressive: true}
observation: {tokens: {layout: driving, width: 16, layers: 1, heads: 2}}
train: {steps: 6, batch_size: 16, checkpoint_every: 6, log_every: 6}
"""


@pytest.fixture(scope="module")
def token_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small store in the driving layout, written without the simulator: random scenes,
    straight-ahead plans."""
    from vqbet_cli.data.store import EpisodeStore

    path = tmp_path_factory.mktemp("tokens") / "scenes.zarr"
    rng = np.random.default_rng(0)
    store = EpisodeStore.create(
        path, env="driving", fps=2.0, obs_keys=["obs"], action_keys=["action"]
    )
    with store as s:
        for _ in range(8):
            obs = np.stack([_scene(rng, int(rng.integers(0, 5))) for _ in range(10)])
            speed = rng.uniform(2, 10, size=(10, 1))
            plan = np.zeros((10, tokens.PLAN_STEPS, 2))
            plan[..., 0] = speed * tokens.PLAN_DT * np.arange(1, tokens.PLAN_STEPS + 1)
            s.append_episode({"obs": obs, "action": plan.reshape(10, -1).astype(np.float32)})
    return path


def test_a_token_run_saves_loads_and_acts_the_same(cli, tmp_path: Path, token_store) -> None:
    from vqbet_cli.artifacts.loader import load_policy
    from vqbet_cli.models.tokens import TokenModel

    config = tmp_path / "tokens.yaml"
    config.write_text(TOKEN_CONFIG)
    run = tmp_path / "run"
    result = cli(
        "train", "--data", token_store, "--run", run, "--config", config, "--device", "cpu"
    )
    assert result.code == 0, result.stderr
    obs = np.stack([_scene(np.random.default_rng(9), k) for k in (0, 3, 7)])
    first, second = load_policy(run), load_policy(run)
    assert isinstance(first.model, TokenModel)
    first.reset(batch_size=3)
    second.reset(batch_size=3)
    np.testing.assert_array_equal(first.act_batch(obs), second.act_batch(obs))
    assert first.act_batch(obs).shape == (3, tokens.ACTION_DIM)
    # A NaN in an object token, or a scene without its objects' numbers: one clear line.
    broken = obs.copy()
    tokens.object_slots(broken)[1, 0, 16] = np.nan
    with pytest.raises(UsageError, match="NaN or inf"):
        first.act_batch(broken)
    with pytest.raises(UsageError, match=f"takes observations of {tokens.OBS_DIM} numbers"):
        first.act_batch(obs[:, : tokens.FIXED_WIDTH])


def test_a_token_run_refuses_data_of_another_width(cli, tmp_path: Path, tiny_data) -> None:
    config = tmp_path / "tokens.yaml"
    config.write_text(TOKEN_CONFIG)
    result = cli("train", "--data", tiny_data, "--run", tmp_path / "r", "--config", config)
    assert result.code != 0
    assert f"token layout takes observations of {tokens.OBS_DIM} numbers" in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
