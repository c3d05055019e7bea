"""Each environment's own evaluation metrics, from finished rollouts.

Registered per environment (`EnvSpec.metrics`); `summarise` adds them to the common ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from vqbet_cli.evaluate.stats import mean_interval, proportion_interval


def pusht_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """Final and max coverage of the T block on its goal (mean and 95% interval)."""
    final = np.array([e.final_info.get("coverage", 0.0) for e in episodes], dtype=np.float64)
    peak = np.array([e.peak.get("coverage", 0.0) for e in episodes], dtype=np.float64)
    return {"final_coverage": mean_interval(final), "max_coverage": mean_interval(peak)}


def entropy_bits(counts: Sequence[int]) -> float:
    """Shannon entropy (bits) of the distribution given by `counts`; 0 for no counts."""
    total = sum(counts)
    if total == 0:
        return 0.0
    # + 0.0 turns the -0.0 of a single outcome into 0.0.
    return float(-sum(c / total * math.log2(c / total) for c in counts if c > 0)) + 0.0


def blockpush_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """p1 (at least one block placed), p2 (both), and which of the 4 orders the completed
    rollouts took, with its entropy (2 bits when all 4 are equally common)."""
    from vqbet_cli.envs.blockpush import N_MODES

    placed = [int(e.final_info.get("n_placed", 0)) for e in episodes]
    counts = [0] * N_MODES
    for e, n in zip(episodes, placed, strict=True):
        mode = int(e.final_info.get("mode", -1))
        if n == 2 and 0 <= mode < N_MODES:
            counts[mode] += 1
    n = len(episodes)
    return {
        "p1": proportion_interval(sum(p >= 1 for p in placed), n),
        "p2": proportion_interval(sum(p >= 2 for p in placed), n),
        "mode_counts": counts,
        "mode_entropy_bits": entropy_bits(counts),
    }


def kitchen_metrics(episodes: Sequence[Any]) -> dict[str, Any]:
    """Tasks completed per episode (of 4): their mean, and p1..p4, the share of episodes
    that completed at least k tasks; and per task, how many episodes completed it
    (`task_counts`) and how many did it first (`first_task_counts`), which show where a
    policy that stalls gets stuck."""
    from vqbet_cli.envs.kitchen import TASKS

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
    return metrics
