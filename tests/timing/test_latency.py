"""Latency timed in interleaved blocks: every method takes turns, none runs all at once."""

from __future__ import annotations

import pytest

from vqbet_cli.timing import measure
from vqbet_cli.timing.latency import (
    LatencySubject,
    block_order,
    interleaved_latency,
    latency_subject,
)


def test_block_order_rotates_every_round() -> None:
    names = ["vqbet", "bc", "diffusion-t"]
    assert block_order(names, 0) == names
    assert block_order(names, 1) == ["bc", "diffusion-t", "vqbet"]
    assert block_order(names, 2) == ["diffusion-t", "vqbet", "bc"]
    assert block_order(names, 3) == names
    assert block_order([], 4) == []


def test_methods_take_turns_block_by_block(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(measure, "LATENCY_CALLS", 12)
    monkeypatch.setattr(measure, "BLOCKS", 3)
    monkeypatch.setattr(measure, "WARMUP", 2)
    calls: list[str] = []

    def recorder(label: str):
        return lambda: calls.append(label)

    subjects = {
        "a": LatencySubject(act=recorder("a"), forward=recorder("a-forward")),
        "b": LatencySubject(act=recorder("b"), forward=None),
    }
    blocks: list[int] = []
    results = interleaved_latency(subjects, on_block=lambda: blocks.append(len(calls)))

    # Round 0: a warms up (2) and runs its block (4), then its forward the same; then b.
    # Round 1 starts with b (rotated), round 2 with a again.
    expected = (
        ["a"] * 6 + ["a-forward"] * 6 + ["b"] * 6
        + ["b"] * 4 + ["a"] * 4 + ["a-forward"] * 4
        + ["a"] * 4 + ["a-forward"] * 4 + ["b"] * 4
    )  # fmt: skip
    assert calls == expected
    assert blocks == [12, 18, 22, 30, 38, 42]
    assert set(results) == {"a", "b"}
    assert "gpt_forward_ms_p50" in results["a"] and "gpt_forward_ms_p50" not in results["b"]
    for row in results.values():
        assert row["latency_ms_p99"] >= row["latency_ms_p50"] >= 0


def test_a_policy_subject_acts_on_its_stream_and_runs_its_gpt() -> None:
    import numpy as np

    from vqbet_cli.artifacts.loader import load_policy

    policy = load_policy("zoo:blockpush")
    subject = latency_subject(policy)
    assert subject.forward is not None
    assert subject.forward().shape[-1] == policy.model.gpt.ln_f.normalized_shape[0]
    subject.act()
    subject.act()
    stream = measure.observations(
        policy.obs_dim,
        measure.WARMUP + measure.LATENCY_CALLS,
        measure.obs_scale(policy.model),
    )
    # The second call saw the stream's second observation, at batch 1.
    assert policy.batch_size == 1
    np.testing.assert_allclose(policy._history[0, -1], stream[1].astype(np.float64))


def test_a_goal_conditioned_policy_is_timed_with_a_commanded_goal() -> None:
    import torch

    from tests.models.tiny import tiny_vqbet
    from vqbet_cli.models.policy import Policy
    from vqbet_cli.models.vqbet import VQBeT

    plain = tiny_vqbet()
    policy = Policy(VQBeT(plain.cfg, 5, plain.tokenizer, goal_window=2), {})
    subject = latency_subject(policy)
    subject.act()  # acts: the subject commanded a goal
    assert subject.forward is not None and subject.forward().shape == (1, 16)
    assert measure.batch_throughput(policy) > 0
    # Training windows carry the goal's tokens before the window's.
    windows = measure._training_windows(policy.model, torch.Generator(), torch.device("cpu"))
    assert windows.shape == (measure.TRAIN_BATCH, 2 + 3, 5)
