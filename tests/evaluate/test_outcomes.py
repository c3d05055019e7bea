"""Outcome labels of rollouts and demos, and their distributions."""

from __future__ import annotations

import math

import pytest

from vqbet_cli.evaluate.outcomes import outcome_summary


def test_outcome_summary_entropy_of_known_distributions() -> None:
    uniform = outcome_summary(["a", "b", "c", "d"] * 5)
    assert uniform["entropy_bits"] == pytest.approx(2.0)
    single = outcome_summary(["a"] * 7 + [None] * 3)
    assert single["entropy_bits"] == 0.0
    assert single["completed"] == 7 and single["episodes"] == 10
    skewed = outcome_summary(["a"] * 3 + ["b"])
    expected = -(0.75 * math.log2(0.75) + 0.25 * math.log2(0.25))
    assert skewed["entropy_bits"] == pytest.approx(expected)
    assert skewed["counts"] == {"a": 3, "b": 1}
    assert outcome_summary([None, None])["entropy_bits"] == 0.0


def test_matched_entropy_is_the_datas_entropy_at_the_policys_sample_size() -> None:
    from vqbet_cli.evaluate.outcomes import matched_entropy_bits

    labels = [f"order {i}" for i in range(64)] + [None] * 10  # 64 distinct: 6 bits in full
    assert matched_entropy_bits(labels, 64) == pytest.approx(6.0)
    assert matched_entropy_bits(labels, 8) == pytest.approx(3.0)  # 8 distinct of 8
    assert matched_entropy_bits(labels, 0) is None and matched_entropy_bits(labels, 65) is None
    two = ["a"] * 50 + ["b"] * 50
    assert 0.9 < matched_entropy_bits(two, 20) <= 1.0
