"""Means with 95% intervals for evaluation metrics."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Z95 = 1.959963984540054


def mean_interval(values: np.ndarray) -> dict[str, float]:
    """Mean and its normal-approximation 95% interval (sample std / sqrt(n))."""
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    mean = float(values.mean()) if n else float("nan")
    half = Z95 * float(values.std(ddof=1)) / math.sqrt(n) if n > 1 else float("nan")
    return {"mean": mean, "ci95_low": mean - half, "ci95_high": mean + half, "n": n}


def proportion_interval(successes: int, n: int) -> dict[str, float]:
    """Share of successes with its Wilson 95% interval (sound near 0 and 1)."""
    if n == 0:
        return {"mean": float("nan"), "ci95_low": float("nan"), "ci95_high": float("nan"), "n": 0}
    p = successes / n
    denom = 1 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    return {"mean": p, "ci95_low": centre - half, "ci95_high": centre + half, "n": n}


def latency_summary(seconds: list[float]) -> dict[str, float]:
    ms = np.asarray(seconds) * 1000.0
    return {
        "latency_ms_p50": float(np.percentile(ms, 50)),
        "latency_ms_p99": float(np.percentile(ms, 99)),
    }


def metric_mean(value: Any) -> float | None:
    """The number a metric of `summarise()` stands for: the mean of a {"mean": ...} result,
    or a plain number; None for anything else (labels, counts per outcome, flags)."""
    if isinstance(value, dict):
        value = value.get("mean")
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)
