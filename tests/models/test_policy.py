"""Policy: dead-code masking through the traced and the eager sampling paths."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from tests.train.test_stages import _train_all
from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.artifacts.policy import load_policy_folder
from vqbet_cli.config import BCConfig
from vqbet_cli.data.demonstrations import load_demonstrations
from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.models.interface import WindowChunkModel
from vqbet_cli.models.methods import get_method
from vqbet_cli.models.policy import Policy, SamplingConfig
from vqbet_cli.models.tokenizer import combination_index
from vqbet_cli.train.stages import fit_data


def _codes(policy: Policy, steps: int = 40) -> np.ndarray:
    rng = np.random.default_rng(0)
    policy.reset(64)
    codes = []
    for _ in range(steps):
        policy.act_batch(rng.normal(256, 20, (64, 20)))
        codes.append(policy.last_codes)
    return np.concatenate(codes)


@pytest.mark.parametrize("fast", [True, False])
def test_masked_policy_never_samples_a_dead_combination(
    tmp_path: Path, tiny_data: Path, tiny_config: Path, fast: bool
) -> None:
    run = _train_all(tmp_path, tiny_data, tiny_config)
    model, info = load_policy_folder(run)
    k = model.tokenizer.cfg.codebook_size
    free = _codes(Policy(model, info, SamplingConfig(temperature=2.0), fast=fast))
    used = torch.bincount(combination_index(torch.from_numpy(free), k), minlength=k * k)
    # Declare the combinations the free policy samples most to be dead, and mask them.
    dead = used.argsort(descending=True)[:3]
    model.tokenizer.combo_counts = torch.ones(k * k, dtype=torch.long)
    model.tokenizer.combo_counts[dead] = 0
    masked = Policy(model, info, SamplingConfig(temperature=2.0, mask_dead_codes=True), fast=fast)
    codes = _codes(masked)
    assert (masked.compiled_graph is not None) is fast
    index = combination_index(torch.from_numpy(codes), k)
    assert used[dead].sum() > 0 and not torch.isin(index, dead).any()


def test_masking_is_refused_without_recorded_usage_and_for_baselines(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = _train_all(tmp_path, tiny_data, tiny_config)
    model, info = load_policy_folder(run)
    model.tokenizer.combo_counts = None  # as loaded from a tokenizer made before the record
    with pytest.raises(ArtifactError, match="code combinations"):
        Policy(model, info, SamplingConfig(mask_dead_codes=True))
    demos = load_demonstrations(tiny_data)
    fit = fit_data(demos, np.arange(demos.n_episodes), 1)
    bc = get_method("bc").build(BCConfig(obs_window=2, chunk=1), 20, 2, fit, None)
    with pytest.raises(UsageError, match="VQ-BeT"):
        Policy(bc, {"method": "bc"}, SamplingConfig(mask_dead_codes=True))
    loaded = load_policy(run)
    assert loaded.sampling.mask_dead_codes is False
    # VQ-BeT predicts at every step and averages overlapping chunks unless told otherwise.
    assert loaded.sampling.chunk_mode == "average"


class _CountingModel(WindowChunkModel):
    """Predicts chunks whose entry j of prediction c is 100 c + j, the same for every row."""

    def __init__(self, chunk: int) -> None:
        super().__init__()
        self.cfg = SimpleNamespace(chunk=chunk, obs_window=2)
        self.obs_dim, self.action_dim = 3, 1
        self.register_buffer("calls", torch.zeros(()))

    def predict(self, obs: torch.Tensor, temperature: float, uniforms: object = None) -> tuple:
        entries = 100 * self.calls + torch.arange(self.chunk, dtype=obs.dtype)
        self.calls += 1
        chunks = entries.expand(obs.shape[0], self.chunk)[..., None]
        return chunks, torch.zeros(obs.shape[0], 1, dtype=torch.long)


@pytest.mark.parametrize("chunk", [1, 4])
def test_closed_loop_action_is_the_mean_of_every_prediction_for_its_step(chunk: int) -> None:
    policy = Policy(_CountingModel(chunk), {}, SamplingConfig(chunk_mode="average"))
    policy.reset(2)
    for step in range(10):
        action = policy.act_batch(np.zeros((2, 3)))
        # Prediction c (made at step c) planned 100 c + (step - c) for this step.
        made = range(max(0, step - chunk + 1), step + 1)
        expected = np.mean([100 * c + (step - c) for c in made])
        np.testing.assert_array_equal(action, np.full((2, 1), expected, dtype=np.float32))


def test_receding_horizon_executes_the_first_actions_of_each_chunk() -> None:
    policy = Policy(_CountingModel(4), {}, SamplingConfig(chunk_mode="receding", action_horizon=3))
    policy.reset(1)
    actions = [float(policy.act(np.zeros(3))[0]) for _ in range(7)]
    assert actions == [0, 1, 2, 100, 101, 102, 200]


def test_observations_of_another_size_are_refused_in_words() -> None:
    policy = load_policy("zoo:blockpush")  # 16 observation numbers, BlockPush's
    with pytest.raises(
        UsageError, match=r"takes observations of 16 numbers \(trained on blockpush\); got 20"
    ):
        policy.act(np.zeros(20))
    policy.reset(2)
    with pytest.raises(UsageError, match=r"call reset\(batch_size\) first"):
        policy.act_batch(np.zeros((3, 16)))
    camera = {"img": np.zeros((96, 96, 3), np.uint8), "agent_pos": np.zeros(2)}
    for act in (policy.act, policy.act_batch):
        with pytest.raises(UsageError, match=r"16 numbers .*; got named parts \(agent_pos, img\)"):
            act(camera)


@pytest.mark.parametrize("temperature", [-1.0, float("nan"), float("inf")])
def test_a_temperature_that_is_not_a_finite_number_at_least_0_is_refused(
    temperature: float,
) -> None:
    with pytest.raises(UsageError, match="temperature must be a finite number >= 0"):
        Policy(_CountingModel(4), {}, SamplingConfig(temperature=temperature))


def test_a_negative_sampling_seed_is_refused() -> None:
    with pytest.raises(UsageError, match="sampling seed must be >= 0"):
        Policy(_CountingModel(4), {}, SamplingConfig(seed=-1))


@pytest.mark.parametrize("fast", [True, False])
def test_a_float32_policy_acts_in_float32_close_to_the_float64_one(fast: bool) -> None:
    policies = {
        name: Policy(*_zoo_parts("zoo:pusht"), fast=fast, dtype=name)
        for name in ("float64", "float32")
    }
    assert policies["float32"].dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in policies["float32"].model.parameters())
    rng = np.random.default_rng(0)
    stream = rng.normal(256, 40, (30, 20))
    actions = {}
    for name, policy in policies.items():
        policy.reset(1)
        actions[name] = np.stack([policy.act(obs) for obs in stream])
    assert actions["float32"].dtype == np.float32 and actions["float32"].shape == (30, 2)
    # The same codes (the same uniforms), so only rounding separates them: PushT's actions
    # are pixel targets in the hundreds.
    np.testing.assert_array_equal(policies["float32"].last_codes, policies["float64"].last_codes)
    np.testing.assert_allclose(actions["float32"], actions["float64"], atol=1e-2)
    assert not np.array_equal(actions["float32"], actions["float64"])  # float32 did run


def _zoo_parts(name: str) -> tuple:
    policy = load_policy(name)
    return policy.model, policy.info, policy.sampling


def test_an_unknown_inference_dtype_is_refused_in_words() -> None:
    with pytest.raises(UsageError, match=r"unknown inference dtype 'float16'; choose one of"):
        load_policy("zoo:pusht", dtype="float16")
    with pytest.raises(UsageError, match="unknown inference dtype"):
        Policy(_CountingModel(4), {}, dtype="half")
