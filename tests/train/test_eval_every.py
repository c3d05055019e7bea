"""Periodic closed-loop evaluation during policy training (`train --eval-every`)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from tests.train.conftest import interrupt_after_checkpoint, make_store
from vqbet_cli.artifacts.files import load_tensors, read_manifest
from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.artifacts.runs import save_run_config
from vqbet_cli.cli.runopts import build_config
from vqbet_cli.config import RunConfig
from vqbet_cli.envs.pusht.env import PushTEnv
from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.evaluate import run as evaluate_run
from vqbet_cli.evaluate.rollouts import Episode
from vqbet_cli.train import evaluation
from vqbet_cli.train.stages import train_policy, train_tokenizer

EPISODE_STEPS = 15  # short PushT episodes keep each evaluation well under a second


class ShortPushT(PushTEnv):
    """PushT truncated after a few steps."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**{"max_steps": EPISODE_STEPS, **kwargs})


def use_short_pusht(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the registry's `pusht` the short one (evaluations build their envs by name)."""
    from vqbet_cli.envs import registry

    spec = dataclasses.replace(registry.ENVS["pusht"], env_class=lambda: ShortPushT)
    monkeypatch.setitem(registry.ENVS, "pusht", spec)


@pytest.fixture(autouse=True)
def _short_pusht(monkeypatch: pytest.MonkeyPatch) -> None:
    use_short_pusht(monkeypatch)


EVAL = {"eval_every": 5, "eval_episodes": 3, "checkpoint_every": 5, "keep_checkpoints": 10}


def _run(tmp_path: Path, data: Path, config: Path, name: str, **train: Any) -> RunConfig:
    cfg = build_config(tmp_path / name, data, config, {"train": train})
    save_run_config(tmp_path / name, cfg)
    return cfg


def _tokenized(tmp_path: Path, data: Path, config: Path, name: str = "base") -> Path:
    """A run with its tokenizer trained, to copy for each policy training."""
    run = tmp_path / name
    train_tokenizer(run, _run(tmp_path, data, config, name))
    return run


def _copy_run(base: Path, tmp_path: Path, data: Path, config: Path, name: str, **train: Any):
    shutil.copytree(base, tmp_path / name)
    return tmp_path / name, _run(tmp_path, data, config, name, **train)


def _evals(run: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run / "policy/evals.jsonl").read_text().splitlines()]


def _assert_same_tensors(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def _scripted(monkeypatch: pytest.MonkeyPatch, values: dict[int, float]) -> list[int]:
    """Evaluations whose main metric is `values[step]`, without rollouts; returns the steps
    evaluated, in order."""
    evaluated: list[int] = []

    def run_episodes(policy: Any, env: str, seeds: list[int], **_: Any) -> list[Episode]:
        evaluated.append(policy.info["checkpoint"])
        return [Episode(seed, final_info={"step": policy.info["checkpoint"]}) for seed in seeds]

    def summarise(
        env: str, seeds: list[int], episodes: list[Episode], data_labels: Any = None
    ) -> dict[str, Any]:
        value = values[episodes[0].final_info["step"]]
        return {
            "env": env,
            "episodes": len(seeds),
            "seed0": seeds[0],
            "success_rate": {"mean": 0.0, "n": len(seeds)},
            "final_coverage": {"mean": value, "ci95_low": 0.0, "ci95_high": 1.0},
            "max_coverage": {"mean": value + 0.1},
            "mode_counts": [1, 2],
        }

    monkeypatch.setattr(evaluate_run, "run_episodes", run_episodes)
    monkeypatch.setattr(evaluate_run, "summarise", summarise)
    return evaluated


def test_evals_are_recorded_and_the_best_is_kept_as_a_policy(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    base = _tokenized(tmp_path, tiny_data, tiny_config)
    run, cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "evals", **EVAL)
    metrics = train_policy(run, cfg)
    records = _evals(run)
    assert [r["step"] for r in records] == [5, 10, 15, 20]
    for record in records:
        assert record["metric"] == "final_coverage" and 0.0 <= record["value"] <= 1.0
        assert record["success_rate"] in (0.0, 1 / 3, 2 / 3, 1.0)
        assert (record["episodes"], record["seed0"]) == (3, 200000)
        assert set(record["metrics"]) == {"max_coverage", "mean_steps", "entropy_bits"}
        assert record["metrics"]["mean_steps"] == EPISODE_STEPS
    values = [r["value"] for r in records]
    best = records[int(np.argmax(values))]  # the first of the highest
    manifest = read_manifest(run / "policy/best", "policy")  # verifies every file's hash
    assert manifest["step"] == best["step"] and manifest["value"] == best["value"]
    assert manifest["metric"] == "final_coverage"
    assert manifest["tokenizer_hash"] == read_manifest(run / "tokenizer")["content_hash"]
    best_metrics = json.loads((run / "policy/best/metrics.json").read_text())
    assert best_metrics["training"]["steps"] == best["step"]
    assert best_metrics["evaluation"] == best
    summary = {"metric": "final_coverage", "best_step": best["step"], "best_value": best["value"]}
    assert metrics["evals"] == {**summary, "evaluations": 4}
    assert json.loads((run / "policy/metrics.json").read_text())["evals"] == metrics["evals"]
    read_manifest(run / "policy", "policy")  # the final policy, evals.jsonl included
    assert not (run / "eval").exists()  # the evaluations write nothing beside evals.jsonl

    # The best policy loads by name and is exactly that step's checkpoint.
    step_dir = run / f"policy/checkpoints/step_{best['step']:07d}"
    _assert_same_tensors(
        load_tensors(run / "policy/best/weights.safetensors"),
        load_tensors(step_dir / "model.safetensors"),
    )
    loaded = load_policy(run, checkpoint="best")
    at_step = load_policy(run, checkpoint=best["step"])
    _assert_same_tensors(loaded.model.state_dict(), at_step.model.state_dict())
    assert loaded.info["step"] == best["step"] and loaded.env == "pusht"
    obs = np.full(20, 256.0, dtype=np.float32)
    assert np.array_equal(loaded.act(obs), at_step.act(obs))


def test_evaluating_does_not_change_training(
    tmp_path: Path, tiny_data: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    base = _tokenized(tmp_path, tiny_data, tiny_config)
    plain, plain_cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "plain")
    train_policy(plain, plain_cfg)
    evaluated, evaluated_cfg = _copy_run(
        base, tmp_path, tiny_data, tiny_config, "evaluated", **EVAL
    )
    train_policy(evaluated, evaluated_cfg)
    assert len(_evals(evaluated)) == 4

    # An evaluation that draws from every global generator and leaves the model in eval
    # mode must not change training either.
    import random

    real = evaluate_run.run_episodes

    def noisy(policy: Any, env: str, seeds: list[int], **kwargs: Any) -> Any:
        torch.rand(3), np.random.rand(3), random.random()
        model.eval()
        return real(policy, env, seeds, **kwargs)

    real_init = evaluation.PeriodicEvaluation.__init__

    def init(self: Any, run: Path, m: Any, **kwargs: Any) -> None:
        nonlocal model
        model = m
        real_init(self, run, m, **kwargs)

    model: Any = None
    monkeypatch.setattr(evaluate_run, "run_episodes", noisy)
    monkeypatch.setattr(evaluation.PeriodicEvaluation, "__init__", init)
    noisy_run, noisy_cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "noisy", **EVAL)
    train_policy(noisy_run, noisy_cfg)

    expected = load_tensors(plain / "policy/weights.safetensors")
    for run in (evaluated, noisy_run):
        _assert_same_tensors(expected, load_tensors(run / "policy/weights.safetensors"))

    def losses(run: Path) -> list[dict[str, Any]]:
        rows = (json.loads(line) for line in (run / "policy/log.jsonl").read_text().splitlines())
        return [
            {k: v for k, v in r.items() if k not in ("samples_per_s", "elapsed_s")} for r in rows
        ]

    assert losses(plain) == losses(evaluated) == losses(noisy_run)
    assert not (plain / "policy/best").exists() and not (plain / "policy/evals.jsonl").exists()
    assert "evals" not in json.loads((plain / "policy/metrics.json").read_text())


def test_a_later_tie_is_not_better_and_pruning_keeps_best(
    tmp_path: Path, tiny_data: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    evaluated = _scripted(monkeypatch, {5: 0.2, 10: 0.5, 15: 0.5, 20: 0.1})
    base = _tokenized(tmp_path, tiny_data, tiny_config)
    train = {**EVAL, "keep_checkpoints": 1}
    run, cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "tie", **train)
    metrics = train_policy(run, cfg)
    assert evaluated == [5, 10, 15, 20]
    assert [(r["step"], r["value"]) for r in _evals(run)] == [
        (5, 0.2),
        (10, 0.5),
        (15, 0.5),
        (20, 0.1),
    ]
    assert _evals(run)[0]["metrics"] == {"max_coverage": pytest.approx(0.3)}
    assert metrics["evals"]["best_step"] == 10
    assert [p.name for p in (run / "policy/checkpoints").iterdir()] == ["step_0000020"]
    assert read_manifest(run / "policy/best", "policy")["step"] == 10
    best = load_tensors(run / "policy/best/weights.safetensors")
    last = load_tensors(run / "policy/weights.safetensors")
    assert any(not torch.equal(best[k], last[k]) for k in best)

    # A fresh run over the same folder forgets the old evaluations and best.
    plain = build_config(run, tiny_data, tiny_config, {"train": {"eval_every": 0}})
    train_policy(run, plain)
    assert not (run / "policy/best").exists() and not (run / "policy/evals.jsonl").exists()
    with pytest.raises(ArtifactError, match="no best policy"):
        load_policy(run, checkpoint="best")


def test_resume_gives_the_same_evals_and_best(
    tmp_path: Path, tiny_data: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    base = _tokenized(tmp_path, tiny_data, tiny_config)
    whole, whole_cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "whole", **EVAL)
    train_policy(whole, whole_cfg)
    # Stopped right after the checkpoint at step 10, before its evaluation, then resumed.
    parts, parts_cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "parts", **EVAL)
    interrupt_after_checkpoint(monkeypatch, 10)
    with pytest.raises(KeyboardInterrupt):
        train_policy(parts, parts_cfg)
    assert [r["step"] for r in _evals(parts)] == [5]
    train_policy(parts, parts_cfg, resume=True)
    assert (parts / "policy/evals.jsonl").read_text() == (whole / "policy/evals.jsonl").read_text()
    for name in ("best/weights.safetensors", "weights.safetensors"):
        _assert_same_tensors(
            load_tensors(whole / "policy" / name), load_tensors(parts / "policy" / name)
        )
    step = read_manifest(whole / "policy/best")["step"]
    assert read_manifest(parts / "policy/best", "policy")["step"] == step


def test_ctrl_c_during_an_evaluation_leaves_valid_artefacts_and_resumes(
    tmp_path: Path, tiny_data: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    values = {5: 0.2, 10: 0.5, 15: 0.5, 20: 0.1}
    base = _tokenized(tmp_path, tiny_data, tiny_config)
    _scripted(monkeypatch, values)
    whole, whole_cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "whole", **EVAL)
    train_policy(whole, whole_cfg)

    evaluated = _scripted(monkeypatch, values)
    scripted = evaluate_run.run_episodes

    def interrupted(policy: Any, env: str, seeds: list[int], **kwargs: Any) -> Any:
        if policy.info["checkpoint"] == 15:
            monkeypatch.setattr(evaluate_run, "run_episodes", scripted)
            raise KeyboardInterrupt
        return scripted(policy, env, seeds, **kwargs)

    monkeypatch.setattr(evaluate_run, "run_episodes", interrupted)
    parts, parts_cfg = _copy_run(base, tmp_path, tiny_data, tiny_config, "parts", **EVAL)
    with pytest.raises(KeyboardInterrupt):
        train_policy(parts, parts_cfg)
    assert [r["step"] for r in _evals(parts)] == [5, 10]
    assert read_manifest(parts / "policy/best", "policy")["step"] == 10
    assert not list((parts / "policy").glob(".*"))  # no half-written best
    assert (parts / "policy/checkpoints/step_0000015").is_dir()
    train_policy(parts, parts_cfg, resume=True)
    # The resumed run re-evaluates step 15 and keeps step 10, as the uninterrupted one did.
    assert evaluated == [5, 10, 15, 20]
    assert (parts / "policy/evals.jsonl").read_text() == (whole / "policy/evals.jsonl").read_text()
    assert read_manifest(parts / "policy/best", "policy")["step"] == 10
    _assert_same_tensors(
        load_tensors(whole / "policy/best/weights.safetensors"),
        load_tensors(parts / "policy/best/weights.safetensors"),
    )


def test_an_unregistered_environment_is_refused_before_training(
    tmp_path: Path, tiny_config: Path
) -> None:
    data = make_store(tmp_path / "elsewhere.zarr")
    import zarr

    zarr.open_group(str(data), mode="r+").attrs["env"] = "elsewhere"
    base = _tokenized(tmp_path, data, tiny_config)
    run, cfg = _copy_run(base, tmp_path, data, tiny_config, "refused", **EVAL)
    with pytest.raises(UsageError, match="environment 'elsewhere' is not registered"):
        train_policy(run, cfg)
    assert not (run / "policy").exists()


def test_eval_settings_are_validated() -> None:
    from vqbet_cli.config import TrainConfig

    TrainConfig(eval_every=0).validate()
    for bad in ({"eval_every": -1}, {"eval_episodes": 0}, {"eval_seed": -5}):
        with pytest.raises(UsageError):
            TrainConfig(**bad).validate()
    assert evaluation.eval_seeds(TrainConfig(eval_episodes=3, eval_seed=7)) == [7, 8, 9]
    steps = [
        s for s in range(1, 21) if evaluation.is_eval_step(s, TrainConfig(steps=20, eval_every=8))
    ]
    assert steps == [8, 16, 20]
