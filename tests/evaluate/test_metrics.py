import math

import pytest

from vqbet_cli.envs.blockpush.metrics import blockpush_metrics
from vqbet_cli.envs.pusht.metrics import pusht_metrics
from vqbet_cli.evaluate.rollouts import Episode
from vqbet_cli.stats import entropy_bits


def _episode(**info: object) -> Episode:
    ep = Episode(seed=0)
    ep.record_info(dict(info))
    return ep


def test_entropy_bits() -> None:
    assert entropy_bits([5, 5, 5, 5]) == pytest.approx(2.0)
    assert str(entropy_bits([10, 0, 0, 0])) == "0.0"  # not -0.0
    assert entropy_bits([0, 0]) == 0.0
    assert entropy_bits([1, 3]) == pytest.approx(-(0.25 * math.log2(0.25) + 0.75 * math.log2(0.75)))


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


def test_kitchen_metrics_count_tasks_per_episode() -> None:
    from vqbet_cli.envs.kitchen.metrics import kitchen_metrics

    episodes = [_episode(tasks_done=d) for d in (4, 4, 3, 1, 0)]
    m = kitchen_metrics(episodes)
    assert m["tasks_mean"]["mean"] == pytest.approx(12 / 5)
    assert [m[f"p{k}"]["mean"] for k in range(1, 5)] == pytest.approx([0.8, 0.6, 0.6, 0.4])


def test_kitchen_metrics_count_each_task_and_which_came_first() -> None:
    from vqbet_cli.envs.kitchen.env import TASKS
    from vqbet_cli.envs.kitchen.metrics import kitchen_metrics

    # Task indices in the order done; the last episode did nothing.
    episodes = [
        _episode(tasks_done=2, completed=[0, 1]),
        _episode(tasks_done=1, completed=[1]),
        _episode(tasks_done=3, completed=[0, 2, 1]),
        _episode(tasks_done=0, completed=[]),
    ]
    m = kitchen_metrics(episodes)
    assert m["task_counts"] == {t: [2, 3, 1, 0, 0, 0, 0][i] for i, t in enumerate(TASKS)}
    assert m["first_task_counts"] == {t: [2, 1, 0, 0, 0, 0, 0][i] for i, t in enumerate(TASKS)}
