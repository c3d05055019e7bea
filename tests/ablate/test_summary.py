"""The ablation table's statistics: intervals over seeds, or over episodes for one seed."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from vqbet_cli.ablate.summary import TABLE_MD, aggregate, table_rows, write_outputs
from vqbet_cli.stats import proportion_interval


def _arm(variant: str, seed: int, successes: int, entropy: float) -> dict[str, Any]:
    p2 = proportion_interval(successes, 100)
    return {
        "variant": variant,
        "label": variant,
        "seed": seed,
        "metrics": {"p2": p2["mean"], "entropy_bits": entropy},
        "summary": {"p2": p2, "entropy_bits": entropy},
    }


def test_one_seed_takes_the_evaluations_interval_over_episodes() -> None:
    arms = [_arm("base", 0, 56, 1.9), _arm("beta-1", 0, 40, 1.7)]
    summary = aggregate(arms, ["base", "beta-1"])
    assert summary["interval_over"] == "episodes"
    stat = summary["variants"]["base"]["p2"]
    wilson = proportion_interval(56, 100)
    assert stat["mean"] == pytest.approx(0.56)
    assert (stat["ci95_low"], stat["ci95_high"]) == (wilson["ci95_low"], wilson["ci95_high"])
    # A metric the evaluation gives no interval for keeps none.
    assert math.isnan(summary["variants"]["base"]["entropy_bits"]["ci95_low"])
    # One pair of values: a difference, without an interval.
    delta = summary["variants"]["beta-1"]["p2"]["delta"]
    assert delta["mean"] == pytest.approx(-0.16)
    assert math.isnan(delta["ci95_low"])
    header, rows = table_rows(summary)
    assert header[1] == "p2 (95% CI over episodes)"
    assert rows[0][1] == f"0.560 ({wilson['ci95_low']:.3f} .. {wilson['ci95_high']:.3f})"
    assert rows[1][2] == "-0.160"


def test_several_seeds_keep_the_student_t_interval_over_seeds() -> None:
    arms = [
        _arm("base", 0, 50, 1.9),
        _arm("base", 1, 60, 1.8),
        _arm("beta-1", 0, 40, 1.7),
        _arm("beta-1", 1, 44, 1.6),
    ]
    summary = aggregate(arms, ["base", "beta-1"])
    assert summary["interval_over"] == "seeds"
    stat = summary["variants"]["base"]["p2"]
    # Student t with one degree of freedom over 0.50 and 0.60: 0.55 +- 12.706 * 0.05.
    assert stat["ci95_low"] == pytest.approx(0.55 - 12.706 * 0.05)
    assert stat["ci95_high"] == pytest.approx(0.55 + 12.706 * 0.05)
    assert table_rows(summary)[0][1] == "p2 (95% CI over seeds)"


def test_the_table_file_says_what_its_intervals_are_over(tmp_path: Path) -> None:
    plan = {"base": "runs/bp", "seeds": [0], "steps": 100, "episodes": 100, "eval_seed": 7}
    summary = aggregate([_arm("base", 0, 56, 1.9)], ["base"])
    write_outputs(tmp_path, plan, summary, [])
    text = (tmp_path / TABLE_MD).read_text()
    assert "Intervals: over the evaluation episodes" in text
    assert "| variant | p2 (95% CI over episodes) |" in text


def test_ranking_orders_by_the_main_metric_and_keeps_ties_in_study_order() -> None:
    from vqbet_cli.ablate.summary import ranking

    arms = [_arm("base", 0, 40, 1.0), _arm("bc", 0, 70, 0.5), _arm("bet", 0, 40, 1.5)]
    assert ranking(aggregate(arms, ["base", "bc", "bet"])) == ["bc", "base", "bet"]
    # A variant without a value goes last, even below a value of 0.
    none = {**_arm("bet", 0, 0, 0.0), "metrics": {"p2": None, "entropy_bits": 0.0}}
    missing = [_arm("base", 0, 0, 1.0), arms[1], none]
    assert ranking(aggregate(missing, ["base", "bc", "bet"])) == ["bc", "base", "bet"]
