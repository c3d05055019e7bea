"""The moving average of the weights (Diffusion Policy's EMA): schedule, update, resume."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.train.conftest import interrupt_after_checkpoint, make_store
from vqbet_cli.artifacts.files import load_tensors
from vqbet_cli.artifacts.policy import load_checkpoint_model
from vqbet_cli.artifacts.runs import save_run_config
from vqbet_cli.cli.runopts import build_config
from vqbet_cli.errors import ArtifactError
from vqbet_cli.train.average import WeightAverage, average_decay
from vqbet_cli.train.stages import train_policy

DIFFUSION = """\
method: diffusion-c
diffusion: {obs_window: 2, chunk: 4, hidden: 16, levels: 1, groups: 4, train_steps: 10,
  inference_steps: 2, ema_power: 0.75}
train: {steps: 12, batch_size: 16, warmup_steps: 2, checkpoint_every: 6, log_every: 3}
"""


def test_decay_follows_the_power_schedule_up_to_its_cap() -> None:
    assert average_decay(0, 0.75, 0.9999) == 0.0  # the first step copies the weights
    assert average_decay(3, 0.75, 0.9999) == pytest.approx(1 - 4**-0.75)
    assert average_decay(10**9, 0.75, 0.9999) == 0.9999
    assert average_decay(5, 0.0, 0.9999) == 0.0  # power 0: the average is the weights


def test_update_blends_parameters_and_copies_buffers() -> None:
    model = torch.nn.BatchNorm1d(3)
    average = WeightAverage(model, power=1.0, max_decay=0.9999)
    with torch.no_grad():
        model.weight.fill_(2.0)
        model.running_mean.fill_(5.0)
    average.update(model, 0)  # decay 0: a copy
    assert torch.equal(average.model.weight, model.weight)
    with torch.no_grad():
        model.weight.fill_(4.0)
    average.update(model, 1)  # decay 1 - 1/2
    torch.testing.assert_close(average.model.weight, torch.full((3,), 3.0))
    assert torch.equal(average.model.running_mean, torch.full((3,), 5.0))
    assert not average.model.weight.requires_grad and model.weight.requires_grad


@pytest.fixture(autouse=True)
def _one_thread() -> object:
    """Small convolutions run far slower when threads compete for a busy machine."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def _run(tmp_path: Path, name: str, text: str) -> tuple[Path, object]:
    data = tmp_path / "demos.zarr"
    if not data.exists():
        make_store(data)
    (tmp_path / f"{name}.yaml").write_text(text)
    run = tmp_path / name
    cfg = build_config(run, data, tmp_path / f"{name}.yaml", {})
    save_run_config(run, cfg)
    return run, cfg


def test_the_policy_is_the_average_and_resuming_reproduces_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole, cfg = _run(tmp_path, "whole", DIFFUSION)
    train_policy(whole, cfg)
    saved = load_tensors(whole / "policy" / "weights.safetensors")
    ckpt = whole / "policy" / "checkpoints" / "step_0000012"
    averaged = load_tensors(ckpt / "averaged.safetensors")
    raw = load_tensors(ckpt / "model.safetensors")
    # What ships is the average, not the last weights; a checkpoint loads as the average.
    assert all(torch.equal(saved[k], averaged[k]) for k in saved)
    assert any(not torch.equal(saved[k], raw[k]) for k in saved)
    model, _ = load_checkpoint_model(whole, 12)
    assert all(torch.equal(v, averaged[k]) for k, v in model.state_dict().items())

    # Interrupted after the checkpoint at step 6 and resumed: the same average.
    parts, cfg = _run(tmp_path, "parts", DIFFUSION)
    interrupt_after_checkpoint(monkeypatch, 6)
    with pytest.raises(KeyboardInterrupt):
        train_policy(parts, cfg)
    train_policy(parts, cfg, resume=True)
    resumed = load_tensors(parts / "policy" / "weights.safetensors")
    assert all(torch.equal(saved[k], resumed[k]) for k in saved)


def test_without_the_average_the_raw_weights_ship(tmp_path: Path) -> None:
    run, cfg = _run(tmp_path, "raw", DIFFUSION.replace("ema_power: 0.75", "ema_power: 0"))
    train_policy(run, cfg)
    ckpt = run / "policy" / "checkpoints" / "step_0000012"
    assert not (ckpt / "averaged.safetensors").exists()
    saved = load_tensors(run / "policy" / "weights.safetensors")
    raw = load_tensors(ckpt / "model.safetensors")
    assert all(torch.equal(saved[k], raw[k]) for k in saved)
    # Its checkpoints cannot be resumed by a config that keeps an average.
    averaging = build_config(run, cfg.data, None, {})
    averaging.diffusion.ema_power = 0.75
    with pytest.raises(ArtifactError, match="no weight average"):
        train_policy(run, averaging, resume=True)
