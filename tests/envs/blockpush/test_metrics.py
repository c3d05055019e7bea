"""blockpush's own metrics and outcome labels (envs/blockpush/metrics.py)."""

from __future__ import annotations

import numpy as np
import pytest

from vqbet_cli.envs.blockpush.metrics import (
    blockpush_data_outcome,
    blockpush_metrics,
    blockpush_outcome,
)
from vqbet_cli.evaluate.rollouts import Episode
from vqbet_cli.stats import entropy_bits


def _episode(**info: object) -> Episode:
    ep = Episode(seed=0)
    ep.record_info(dict(info))
    return ep


def test_blockpush_metrics_count_completed_modes_only() -> None:
    episodes = [
        _episode(n_placed=2, mode=0),
        _episode(n_placed=2, mode=3),
        _episode(n_placed=2, mode=3),
        _episode(n_placed=1, mode=1),  # not completed: no mode counted
        _episode(n_placed=0, mode=-1),
    ]
    m = blockpush_metrics(episodes)
    assert m["p1"]["mean"] == pytest.approx(4 / 5)
    assert m["p2"]["mean"] == pytest.approx(3 / 5)
    assert m["mode_counts"] == [1, 0, 0, 2]
    assert m["mode_entropy_bits"] == pytest.approx(entropy_bits([1, 2]))


def test_blockpush_labels_agree_between_rollouts_and_data() -> None:
    from vqbet_cli.envs.blockpush.env import mode_name

    assert blockpush_outcome({"n_placed": 1, "mode": 2}) is None
    assert blockpush_outcome({"n_placed": 2, "mode": 2}) == mode_name(2)
    assert blockpush_data_outcome({}, {"mode": np.int64(2)}) == mode_name(2)
    assert blockpush_data_outcome({}, {"mode": np.int64(-1)}) is None
