"""The training measurement's peak memory is the child's own, not its parent's."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from vqbet_cli.timing.measure import training_speed


@pytest.mark.slow  # about 16 s on a 2-core CPU
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_training_peak_leaves_out_the_parents_memory() -> None:
    baseline = training_speed("zoo:blockpush", "bc", "cpu", 1, 10)["train_peak_mb"]
    ballast = np.ones(600 * 2**20 // 8)  # 600 MB, every page touched
    loaded = training_speed("zoo:blockpush", "bc", "cpu", 1, 10)["train_peak_mb"]
    assert ballast.sum() > 0
    # A peak that kept the memory image the child was forked from would read ~600 MB more.
    assert 0 < baseline < 200 and 0 < loaded < 200
    assert abs(loaded - baseline) < 50
