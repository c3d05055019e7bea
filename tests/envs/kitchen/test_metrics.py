"""kitchen's own metrics and outcome labels (envs/kitchen/metrics.py)."""

from __future__ import annotations

import pytest

from vqbet_cli.evaluate.rollouts import Episode

"""Outcome labels of rollouts and demos, and their distributions."""


def _episode(**info: object) -> Episode:
    ep = Episode(seed=0)
    ep.record_info(dict(info))
    return ep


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
