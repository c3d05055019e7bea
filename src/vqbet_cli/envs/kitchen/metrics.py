"""Kitchen's own metrics (tasks done, p1..p4, per task) and outcome labels (task order)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.stats import mean_interval, proportion_interval


def kitchen_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """Tasks completed per episode (of 4): their mean, and p1..p4, the share of episodes
    that completed at least k tasks; and per task, how many episodes completed it
    (`task_counts`) and how many did it first (`first_task_counts`), which show where a
    policy that stalls gets stuck."""
    from vqbet_cli.envs.kitchen.env import TASKS

    done = np.array([int(e.final_info.get("tasks_done", 0)) for e in episodes], dtype=np.float64)
    n = len(episodes)
    metrics: dict[str, Any] = {"tasks_mean": mean_interval(done)}
    for k in range(1, 5):
        metrics[f"p{k}"] = proportion_interval(int((done >= k).sum()), n)
    completed = [list(e.final_info.get("completed", [])) for e in episodes]
    metrics["task_counts"] = {
        task: sum(i in tasks for tasks in completed) for i, task in enumerate(TASKS)
    }
    metrics["first_task_counts"] = {
        task: sum(bool(tasks) and tasks[0] == i for tasks in completed)
        for i, task in enumerate(TASKS)
    }
    if episodes and all("commanded_done" in e.final_info for e in episodes):
        # Commanded task sequences (goals.py): tasks done in the commanded order, of 4, and
        # goal_p1..goal_p4, the share of episodes that did at least the first k of them.
        ordered = np.array([int(e.final_info["commanded_done"]) for e in episodes], np.float64)
        metrics["goal_tasks_mean"] = mean_interval(ordered)
        for k in range(1, 5):
            metrics[f"goal_p{k}"] = proportion_interval(int((ordered >= k).sum()), n)
    return metrics


def kitchen_outcome(final_info: Mapping[str, Any]) -> str | None:
    """A Kitchen rollout's label: the order of its 4 tasks, once all 4 are done."""
    from vqbet_cli.envs.kitchen.env import mode_name

    mode = int(final_info.get("mode", -1))
    return mode_name(mode) if mode >= 0 else None


def kitchen_data_outcome(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> str | None:
    """A collected Kitchen demo's label: the order the environment saw (`meta/env_mode`)."""
    from vqbet_cli.envs.kitchen.env import ORDERS, mode_name

    mode = int(meta.get("env_mode", -1)) if "env_mode" in meta else -1
    return mode_name(mode) if 0 <= mode < len(ORDERS) else None
