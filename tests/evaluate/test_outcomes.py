"""Outcome labels of rollouts and demos, and their distributions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vqbet_cli.envs.blockpush.metrics import blockpush_data_outcome, blockpush_outcome
from vqbet_cli.envs.pusht.metrics import pusht_data_outcome, pusht_outcome, turn_label
from vqbet_cli.evaluate.outcomes import outcome_summary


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


def test_blockpush_labels_agree_between_rollouts_and_data() -> None:
    from vqbet_cli.envs.blockpush.env import mode_name

    assert blockpush_outcome({"n_placed": 1, "mode": 2}) is None
    assert blockpush_outcome({"n_placed": 2, "mode": 2}) == mode_name(2)
    assert blockpush_data_outcome({}, {"mode": np.int64(2)}) == mode_name(2)
    assert blockpush_data_outcome({}, {"mode": np.int64(-1)}) is None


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


def test_kitchen_labels_agree_between_rollouts_and_data() -> None:
    from vqbet_cli.envs.kitchen.env import order_mode
    from vqbet_cli.envs.kitchen.metrics import kitchen_data_outcome, kitchen_outcome

    order = ["kettle", "microwave", "top burner", "light switch"]
    mode = order_mode(order)
    label = "kettle > microwave > top burner > light switch"
    assert kitchen_outcome({"mode": mode, "tasks_done": 4}) == label
    assert kitchen_data_outcome({}, {"env_mode": mode}) == label
    assert kitchen_outcome({"mode": -1, "tasks_done": 3}) is None
    assert kitchen_data_outcome({}, {}) is None


def test_matched_entropy_is_the_datas_entropy_at_the_policys_sample_size() -> None:
    from vqbet_cli.evaluate.outcomes import matched_entropy_bits

    labels = [f"order {i}" for i in range(64)] + [None] * 10  # 64 distinct: 6 bits in full
    assert matched_entropy_bits(labels, 64) == pytest.approx(6.0)
    assert matched_entropy_bits(labels, 8) == pytest.approx(3.0)  # 8 distinct of 8
    assert matched_entropy_bits(labels, 0) is None and matched_entropy_bits(labels, 65) is None
    two = ["a"] * 50 + ["b"] * 50
    assert 0.9 < matched_entropy_bits(two, 20) <= 1.0
