"""The zoo listing's one-line summary of each model."""

from __future__ import annotations

from vqbet_cli.cli.zoo import _headline


def _interval(mean: float) -> dict[str, float]:
    return {"mean": mean, "ci95_low": mean - 0.1, "ci95_high": mean + 0.1}


def test_headline_of_a_kitchen_card_counts_tasks() -> None:
    card = {
        "env": "kitchen",
        "eval": {
            "tasks_mean": _interval(3.1),
            "p1": _interval(0.99),
            "p4": _interval(0.4),
            "entropy_bits": 4.5,
        },
    }
    assert _headline(card) == "tasks_mean 3.100, p4 0.400, entropy 4.50 bits"


def test_headline_of_a_blockpush_card_keeps_its_block_metrics() -> None:
    card = {
        "env": "blockpush",
        "eval": {"p1": _interval(0.9), "p2": _interval(0.8), "mode_entropy_bits": 1.9},
    }
    assert _headline(card) == "p2 0.800, p1 0.900, entropy 1.90 bits"


def test_headline_without_metrics_or_a_known_env_is_a_dash() -> None:
    assert _headline({"env": "pusht", "eval": {}}) == "-"
    assert _headline({"env": "nowhere", "eval": {"p1": _interval(0.5)}}) == "-"
