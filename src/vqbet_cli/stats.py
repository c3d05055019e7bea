"""Means with 95% intervals, proportions and entropies: the statistics every result reports."""

from __future__ import annotations

import math
from collections.abc import Sequence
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


# Student's t quantile 0.975 for 1..30 degrees of freedom: few seeds need it, not 1.96.
_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def small_sample_interval(values: np.ndarray) -> dict[str, float]:
    """Mean and its Student-t 95% interval, for a handful of values (one per seed)."""
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    mean = float(values.mean()) if n else float("nan")
    if n < 2:
        return {"mean": mean, "ci95_low": float("nan"), "ci95_high": float("nan"), "n": n}
    t = _T975[n - 2] if n - 1 <= len(_T975) else Z95
    half = t * float(values.std(ddof=1)) / math.sqrt(n)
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


def entropy_bits(counts: Sequence[int]) -> float:
    """Shannon entropy (bits) of the distribution given by `counts`; 0 for no counts."""
    total = sum(counts)
    if total == 0:
        return 0.0
    # + 0.0 turns the -0.0 of a single outcome into 0.0.
    return float(-sum(c / total * math.log2(c / total) for c in counts if c > 0)) + 0.0
