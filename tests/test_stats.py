from __future__ import annotations

import math

import numpy as np
import pytest

from vqbet_cli.stats import entropy_bits, small_sample_interval


def test_small_sample_interval_uses_students_t() -> None:
    stat = small_sample_interval(np.array([0.0, 1.0]))
    # t(0.975, 1 dof) = 12.706; std 0.7071 / sqrt(2) = 0.5.
    assert stat["mean"] == 0.5 and stat["ci95_high"] == pytest.approx(0.5 + 12.706 * 0.5)
    assert np.isnan(small_sample_interval(np.array([0.3]))["ci95_low"])


def test_entropy_bits() -> None:
    assert entropy_bits([5, 5, 5, 5]) == pytest.approx(2.0)
    assert str(entropy_bits([10, 0, 0, 0])) == "0.0"  # not -0.0
    assert entropy_bits([0, 0]) == 0.0
    assert entropy_bits([1, 3]) == pytest.approx(-(0.25 * math.log2(0.25) + 0.75 * math.log2(0.75)))
