"""`vqbet benchmark`: every method measured at the policy's shapes, as JSON."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow  # 10 to 30 s on a 2-core CPU
def test_benchmark_json_has_every_figure(cli, monkeypatch: pytest.MonkeyPatch) -> None:
    from vqbet_cli.timing import measure

    # Fewer calls keep the test short; the training child runs its usual few steps.
    monkeypatch.setattr(measure, "LATENCY_CALLS", 30)
    monkeypatch.setattr(measure, "WARMUP", 5)
    monkeypatch.setattr(measure, "BATCH_CALLS", 3)
    result = cli(
        "benchmark", "--policy", "zoo:blockpush", "--methods", "bc,bet", "--threads", "1", "--json"
    )
    assert result.code == 0, result.stderr
    report = json.loads(result.stdout)
    assert list(report["methods"]) == ["vqbet", "bc", "bet"]  # vqbet is always the yardstick
    assert report["shapes"] == {"obs_dim": 16, "action_dim": 2, "obs_window": 3, "chunk": 1}
    assert report["train_precision"] == "fp32"
    assert report["latency_protocol"] == {"calls": 30, "rounds": measure.BLOCKS, "warmup": 5}
    import torch

    host = report["host"]
    assert host["cpu"] and host["cores"] >= 1 and host["torch"] == torch.__version__
    assert host["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert isinstance(host["tasks_running_elsewhere"], int)  # Linux's run queue, read first
    for row in report["methods"].values():
        for key in (
            "latency_ms_p50",
            "latency_ms_p99",
            "batch64_actions_per_s",
            "train_samples_per_s",
            "params",
        ):
            assert row[key] > 0
        assert row["latency_ms_p99"] >= row["latency_ms_p50"]
    vq = report["methods"]["vqbet"]
    assert vq["gpt_forward_ms_p50"] > 0
    assert vq["act_over_gpt_forward"] == pytest.approx(
        vq["latency_ms_p50"] / vq["gpt_forward_ms_p50"]
    )
    assert report["methods"]["bc"]["latency_ratio_to_vqbet"] == pytest.approx(
        report["methods"]["bc"]["latency_ms_p50"] / vq["latency_ms_p50"]
    )
    # Baselines are built at the reference's shapes: BeT's GPT window is VQ-BeT's.
    assert report["methods"]["bc"]["params"] != vq["params"]


def test_benchmark_refuses_unknown_methods(cli) -> None:
    result = cli("benchmark", "--methods", "vqbet,gail")
    assert result.code == 2
    assert len(result.stderr.strip().splitlines()) == 1


def test_benchmark_measures_every_method_of_the_registry_by_default(cli) -> None:
    from vqbet_cli.models.methods import method_names

    text = " ".join(cli("benchmark", "--help").stdout.replace("│", " ").split())
    assert f"(default: every method, {', '.join(method_names())})" in text


def test_benchmark_refuses_an_unknown_training_precision(cli) -> None:
    result = cli("benchmark", "--policy", "zoo:blockpush", "--precision", "fp8")
    assert result.code != 0
    assert len(result.stderr.strip().splitlines()) == 1 and "fp8" in result.stderr


def test_training_speed_in_bf16_is_measured() -> None:
    from vqbet_cli.timing.measure import training_speed

    row = training_speed("zoo:blockpush", "vqbet", "cpu", 1, 10, "bf16")
    assert row["train_samples_per_s"] > 0 and row["train_peak_mb"] >= 0


def test_benchmark_times_every_method_in_the_inference_dtype_asked_for(
    cli, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vqbet_cli.timing import latency, measure

    monkeypatch.setattr(measure, "LATENCY_CALLS", 10)
    monkeypatch.setattr(measure, "WARMUP", 2)
    monkeypatch.setattr(measure, "BATCH_CALLS", 2)
    monkeypatch.setattr(measure, "training_speed", lambda *a: {"train_samples_per_s": 1.0})
    dtypes = []
    real_subject = latency.latency_subject

    def subject(policy):
        dtypes.append(next(policy.model.parameters()).dtype)
        return real_subject(policy)

    monkeypatch.setattr(latency, "latency_subject", subject)
    result = cli(
        "benchmark", "--policy", "zoo:blockpush", "--methods", "bc", "--dtype", "float32", "--json"
    )
    assert result.code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["inference_dtype"] == "float32"
    import torch

    assert dtypes == [torch.float32, torch.float32]  # vqbet and bc alike
    assert report["methods"]["vqbet"]["gpt_forward_ms_p50"] > 0


def test_benchmark_refuses_an_unknown_inference_dtype(cli) -> None:
    result = cli("benchmark", "--methods", "vqbet", "--dtype", "float16")
    assert result.code == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "float16" in result.stderr
