"""Policy: dead-code masking through the traced and the eager sampling paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.train.test_stages import _train_all
from vqbet_cli.config import BCConfig
from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.models.methods import get_method
from vqbet_cli.models.policy import Policy, SamplingConfig, load_policy
from vqbet_cli.models.tokenizer import combination_index
from vqbet_cli.train.data import load_demonstrations
from vqbet_cli.train.stages import fit_data, load_policy_folder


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
    assert masked._traced if fast else masked._traced is False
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
