"""pusht's own metrics and outcome labels (envs/pusht/metrics.py)."""

from __future__ import annotations

import numpy as np
import pytest

from vqbet_cli.envs.pusht.metrics import (
    pusht_data_outcome,
    pusht_metrics,
    pusht_outcome,
    turn_label,
)
from vqbet_cli.evaluate.rollouts import Episode


def test_pusht_metrics_use_last_and_peak_coverage() -> None:
    ep = Episode(seed=1)
    for cov in (0.2, 0.9, 0.5):
        ep.record_info({"coverage": cov, "is_success": False})
    m = pusht_metrics([ep])
    assert m["final_coverage"]["mean"] == pytest.approx(0.5)
    assert m["max_coverage"]["mean"] == pytest.approx(0.9)
    assert ep.summary() == {
        "seed": 1,
        "steps": 0,
        "success": False,
        "coverage": 0.5,
        "is_success": False,
    }


def test_turn_label() -> None:
    assert turn_label(0.5) == "counter-clockwise"
    assert turn_label(-0.5) == "clockwise"
    assert turn_label(0.05) == "no turn"


def test_pusht_outcome_only_for_successes() -> None:
    assert pusht_outcome({"is_success": False, "block_rotation": 1.0}) is None
    assert pusht_outcome({"is_success": True, "block_rotation": -1.0}) == "clockwise"


def test_pusht_data_outcome_unwraps_the_angle() -> None:
    # From 6.2 rad across the wrap to 0.3 rad: a small counter-clockwise turn, not -5.9.
    angles = np.array([6.2, 6.28, 0.1, 0.3])
    state = np.zeros((4, 5))
    state[:, 4] = angles
    assert pusht_data_outcome({"state": state}, {}) == "counter-clockwise"
    assert pusht_data_outcome({"obs": np.zeros((4, 20))}, {}) is None


def test_pusht_env_reports_its_net_rotation() -> None:
    from vqbet_cli.envs.pusht.env import PushTEnv

    env = PushTEnv()
    _, info = env.reset(seed=3)
    assert info["block_rotation"] == 0.0
    start = env.sim.block.angle
    for _ in range(40):
        _, _, _, _, info = env.step(env.sim.block.position)  # drive into the block
    assert info["block_rotation"] == pytest.approx(env.sim.block.angle - start)
