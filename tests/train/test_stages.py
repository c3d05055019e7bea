from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.train.conftest import interrupt_after_checkpoint, make_store
from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.artifacts.runs import save_run_config
from vqbet_cli.cli.runopts import build_config
from vqbet_cli.errors import ArtifactError, DataError
from vqbet_cli.train.stages import train_policy, train_tokenizer


def _run(tmp_path: Path, data: Path, config: Path, name: str = "run") -> tuple[Path, object]:
    run = tmp_path / name
    cfg = build_config(run, data, config, {})
    save_run_config(run, cfg)
    return run, cfg


def _train_all(tmp_path: Path, data: Path, config: Path, name: str = "run") -> Path:
    run, cfg = _run(tmp_path, data, config, name)
    train_tokenizer(run, cfg)
    train_policy(run, cfg)
    return run


def _actions(run: Path, seed: int = 0) -> np.ndarray:
    from vqbet_cli.models.policy import SamplingConfig

    policy = load_policy(run, sampling=SamplingConfig(seed=seed))
    rng = np.random.default_rng(0)
    policy.reset(3)
    return np.stack([policy.act_batch(rng.normal(256, 20, (3, 20))) for _ in range(6)])


def test_tokenizer_artefact_has_weights_normaliser_metrics_and_manifest(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    metrics = train_tokenizer(run, cfg)
    folder = run / "tokenizer"
    names = {p.name for p in folder.iterdir()}
    assert {
        "weights.safetensors",
        "normalizer.safetensors",
        "config.yaml",
        "metrics.json",
        "manifest.json",
    } <= names
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["kind"] == "tokenizer" and len(manifest["content_hash"]) == 64
    assert manifest["data_fingerprint"] and manifest["package_version"]
    assert set(metrics["holdout"]) >= {"recon_l1", "layers", "distinct_code_combinations"}
    assert len(metrics["holdout"]["layers"]) == 2


def test_save_load_round_trip_gives_identical_actions(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = _train_all(tmp_path, tiny_data, tiny_config)
    first, second = _actions(run), _actions(run)
    np.testing.assert_array_equal(first, second)
    assert first.shape == (6, 3, 2) and np.isfinite(first).all()
    assert not np.array_equal(first, _actions(run, seed=1))  # sampling follows its seed


def test_resume_gives_the_same_result_as_an_uninterrupted_run(
    tmp_path: Path, tiny_data: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole = _train_all(tmp_path, tiny_data, tiny_config, "whole")
    run, cfg = _run(tmp_path, tiny_data, tiny_config, "parts")
    train_tokenizer(run, cfg)
    # Stop after the checkpoint at step 10, as an interruption would, then resume.
    interrupt_after_checkpoint(monkeypatch, 10)
    with pytest.raises(KeyboardInterrupt):
        train_policy(run, cfg)
    train_policy(run, cfg, resume=True)
    from vqbet_cli.artifacts.files import load_tensors

    a = load_tensors(whole / "policy" / "weights.safetensors")
    b = load_tensors(run / "policy" / "weights.safetensors")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    log = [json.loads(line)["step"] for line in (run / "policy/log.jsonl").read_text().splitlines()]
    assert log == [5, 10, 15, 20]
    # Resumed once more with nothing left to do, it still reports the rate it trained at.
    again = train_policy(run, cfg, resume=True)
    assert again["training"]["steps"] == 20 and again["training"]["samples_per_s"] > 0


def test_a_tokenizer_whose_hash_differs_from_the_runs_record_is_refused(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    train_tokenizer(run, cfg)
    other, other_cfg = _run(tmp_path, tiny_data, tiny_config, "other")
    other_cfg.tokenizer.seed = 5
    train_tokenizer(other, other_cfg)
    import shutil

    shutil.rmtree(run / "tokenizer")
    shutil.copytree(other / "tokenizer", run / "tokenizer")
    with pytest.raises(ArtifactError, match="not the one the run recorded"):
        train_policy(run, cfg)


def test_data_with_another_action_dimension_is_refused(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    train_tokenizer(run, cfg)
    cfg.data = str(make_store(tmp_path / "wide.zarr", action_dim=3, obs_dim=21))
    with pytest.raises(DataError, match="actions have 3 dimensions.*trained on 2"):
        train_policy(run, cfg)


def test_a_run_without_tokenizer_is_refused(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    with pytest.raises(ArtifactError, match="has no tokenizer"):
        train_policy(run, cfg)


def test_a_corrupt_weights_file_is_refused(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = _train_all(tmp_path, tiny_data, tiny_config)
    weights = run / "policy" / "weights.safetensors"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match="corrupt or modified"):
        load_policy(run)


def test_run_manifest_is_named_after_its_folder_even_when_copied(tmp_path: Path) -> None:
    import shutil

    from vqbet_cli.artifacts.files import read_manifest
    from vqbet_cli.artifacts.runs import update_run_manifest

    first = tmp_path / "first"
    first.mkdir()
    update_run_manifest(first, tokenizer_hash="abc")
    shutil.copytree(first, tmp_path / "copy")
    manifest = update_run_manifest(tmp_path / "copy", policy_hash="def")
    assert manifest["name"] == "copy" and manifest["tokenizer_hash"] == "abc"
    assert read_manifest(tmp_path / "copy", "run")["policy_hash"] == "def"


def test_tokenizer_records_which_code_combinations_its_data_used(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    from vqbet_cli.artifacts.tokenizer import load_tokenizer

    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    metrics = train_tokenizer(run, cfg)
    tok, _ = load_tokenizer(run / "tokenizer")
    assert tok.combo_counts is not None and tok.combo_counts.shape == (16,)
    assert int(tok.combo_counts.sum()) == metrics["train"]["chunks"]
    assert int(tok.seen_combinations().sum()) == metrics["train"]["distinct_code_combinations"]


def test_code_usage_counted_from_the_data_matches_the_recorded_one(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    from vqbet_cli.artifacts.tokenizer import code_usage_from_data, load_tokenizer

    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    train_tokenizer(run, cfg)
    tok, _ = load_tokenizer(run / "tokenizer")
    assert torch.equal(code_usage_from_data(tok, cfg), tok.combo_counts)


def test_code_usage_is_recounted_from_the_same_data_only(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    from vqbet_cli.artifacts.policy import load_policy_folder
    from vqbet_cli.artifacts.tokenizer import ensure_code_usage

    run = _train_all(tmp_path, tiny_data, tiny_config)
    model, _ = load_policy_folder(run)
    recorded = model.tokenizer.combo_counts
    model.tokenizer.combo_counts = None  # as a tokenizer made before the record loads
    ensure_code_usage(model, run)
    assert torch.equal(model.tokenizer.combo_counts, recorded)
    # Other data under the same path: its fingerprint differs, so nothing is counted.
    make_store(tiny_data.parent / "other.zarr", seed=5)
    import shutil

    shutil.rmtree(tiny_data)
    shutil.move(tiny_data.parent / "other.zarr", tiny_data)
    model.tokenizer.combo_counts = None
    ensure_code_usage(model, run)
    assert model.tokenizer.combo_counts is None


def test_resuming_a_finished_tokenizer_leaves_its_files_alone(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    first = train_tokenizer(run, cfg)
    folder = run / "tokenizer"

    def files() -> dict[str, tuple[int, bytes]]:
        return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in folder.glob("*.*")}

    before = files()
    again = train_tokenizer(run, cfg, resume=True)
    assert files() == before
    assert again["train"] == first["train"]


def test_resuming_with_more_tokenizer_steps_trains_them(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    import dataclasses

    run, cfg = _run(tmp_path, tiny_data, tiny_config)
    train_tokenizer(run, cfg)
    longer = dataclasses.replace(cfg, tokenizer=dataclasses.replace(cfg.tokenizer, steps=40))
    metrics = train_tokenizer(run, longer, resume=True)
    assert metrics["training"]["steps"] == 40
    saved = json.loads((run / "tokenizer" / "metrics.json").read_text())
    assert saved["training"]["steps"] == 40
