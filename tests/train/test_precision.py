"""bf16 mixed-precision policy training: float32 artefacts, the tokenizer's own codes,
the same numbers for the same seed, and clear refusals."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.train.conftest import make_store
from vqbet_cli.artifacts.files import load_tensors
from vqbet_cli.artifacts.runs import save_run_config
from vqbet_cli.cli.runopts import build_config
from vqbet_cli.config import TokenizerConfig
from vqbet_cli.errors import UsageError
from vqbet_cli.models.tokenizer import ActionTokenizer
from vqbet_cli.train.precision import autocast, check_precision
from vqbet_cli.train.stages import train_policy, train_tokenizer


def _train(tmp_path: Path, data: Path, config: Path, name: str, precision: str) -> Path:
    run = tmp_path / name
    cfg = build_config(run, data, config, {"train": {"precision": precision}})
    save_run_config(run, cfg)
    train_tokenizer(run, cfg)
    train_policy(run, cfg)
    return run


def test_bf16_training_writes_float32_weights_and_repeats_exactly(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    first = _train(tmp_path, tiny_data, tiny_config, "a", "bf16")
    second = _train(tmp_path, tiny_data, tiny_config, "b", "bf16")
    full = _train(tmp_path, tiny_data, tiny_config, "c", "fp32")
    a = load_tensors(first / "policy" / "weights.safetensors")
    b = load_tensors(second / "policy" / "weights.safetensors")
    c = load_tensors(full / "policy" / "weights.safetensors")
    assert a.keys() == b.keys() == c.keys()
    for key in a:
        assert a[key].dtype == torch.float32, key
        assert torch.equal(a[key], b[key]), key  # same seed, same numbers
        assert torch.isfinite(a[key]).all(), key
    # bf16 is a different computation, not a relabelled fp32 run.
    assert any(not torch.equal(a[key], c[key]) for key in a)


def test_codes_under_autocast_are_the_tokenizers_own() -> None:
    torch.manual_seed(0)
    tok = ActionTokenizer(TokenizerConfig(chunk=1, layers=2, codebook_size=8, latent_dim=64), 3)
    chunks = torch.randn(4096, 1, 3)
    tok.train()
    tok(chunks)  # k-means initialises the codebooks
    tok.eval()
    plain = tok.encode(chunks)
    with autocast("bf16", torch.device("cpu")):
        mixed = tok.encode(chunks)
        decoded = tok.decode(mixed)
    assert torch.equal(plain, mixed)
    assert decoded.dtype == torch.float32


def test_unknown_precisions_and_unsupported_devices_are_refused(
    tmp_path: Path, tiny_config: Path
) -> None:
    with pytest.raises(UsageError, match="precision"):
        check_precision("fp16", torch.device("cpu"))
    with pytest.raises(UsageError, match="mps"):
        check_precision("bf16", torch.device("mps"))
    data = make_store(tmp_path / "d.zarr")
    with pytest.raises(UsageError, match="precision"):
        build_config(tmp_path / "run", data, tiny_config, {"train": {"precision": "half"}})


def test_train_cli_takes_precision_and_refuses_a_bad_one(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = tmp_path / "run"
    common = ["train", "--data", str(tiny_data), "--config", str(tiny_config), "--run", str(run)]
    bad = cli(*common, "--precision", "fp8")
    assert bad.code != 0 and len(bad.stderr.strip().splitlines()) == 1
    assert "fp8" in bad.stderr
    assert not (run / "policy").exists()
    good = cli(*common, "--device", "cpu", "--precision", "bf16")
    assert good.code == 0, good.stderr
    from vqbet_cli.artifacts.runs import load_run_config

    assert load_run_config(run).train.precision == "bf16"
