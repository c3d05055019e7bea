"""report.md names every artefact hash; two evaluations compare metric by metric."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vqbet_cli.errors import ArtifactError
from vqbet_cli.evaluate.report import compare_rows, metric_rows, read_metrics, write_report

METRICS = {
    "env": "blockpush",
    "episodes": 10,
    "seed0": 100000,
    "success_rate": {"mean": 0.4, "ci95_low": 0.17, "ci95_high": 0.69, "n": 10},
    "p2": {"mean": 0.4, "ci95_low": 0.17, "ci95_high": 0.69, "n": 10},
    "entropy_bits": 1.5,
    "outcomes": {"a": 2, "b": 2},
    "data_outcomes": {"a": 50, "b": 40, "c": 10},
    "data_entropy_bits": 1.36,
    "policy": "zoo/blockpush",
}


def test_report_names_every_artefact_hash(tmp_path: Path) -> None:
    plot = tmp_path / "trajectories.png"
    plot.write_bytes(b"\x89PNG fake")
    hashes = {"policy": "a" * 64, "tokenizer": "b" * 64, "data (fingerprint)": None}
    path = write_report(tmp_path, METRICS, "vqbet eval --episodes 10", "0.1.0", hashes, [plot])
    text = path.read_text()
    for digest in ("a" * 64, "b" * 64):
        assert digest in text
    from vqbet_cli.artifacts.files import sha256_file

    assert sha256_file(plot) in text
    assert "![trajectories](trajectories.png)" in text
    assert "`vqbet eval --episodes 10`" in text and "vqbet 0.1.0" in text
    assert "| c | 0 | 10 |" in text  # an outcome only the data has
    assert "| p2 | 0.4 | 0.170 .. 0.690 |" in text


def test_metric_rows_skip_bookkeeping() -> None:
    names = [name for name, _, _ in metric_rows(METRICS)]
    assert names == ["success_rate", "p2", "entropy_bits", "data_entropy_bits"]


def test_compare_rows_give_differences() -> None:
    other = {**METRICS, "p2": {"mean": 0.7}, "entropy_bits": 2.0, "p1": {"mean": 0.9}}
    rows = {name: (a, b, d) for name, a, b, d in compare_rows(METRICS, other)}
    assert rows["p2"] == pytest.approx((0.4, 0.7, 0.3))
    assert rows["entropy_bits"] == (1.5, 2.0, 0.5)
    assert rows["p1"] == (None, 0.9, None)


def test_read_metrics_refuses_what_is_not_an_evaluation(tmp_path: Path) -> None:
    with pytest.raises(ArtifactError, match="no evaluation"):
        read_metrics(tmp_path)
    (tmp_path / "metrics.json").write_text("{not json")
    with pytest.raises(ArtifactError, match="not a readable"):
        read_metrics(tmp_path)
    (tmp_path / "metrics.json").write_text(json.dumps({"x": 1}))
    with pytest.raises(ArtifactError, match="not an evaluation"):
        read_metrics(tmp_path / "metrics.json")


def test_report_lists_kitchen_tasks_when_counted(tmp_path: Path) -> None:
    kitchen = {
        **METRICS,
        "env": "kitchen",
        "task_counts": {"microwave": 7, "kettle": 3},
        "first_task_counts": {"microwave": 5, "kettle": 1},
    }
    text = write_report(tmp_path, kitchen, "vqbet eval", "0.1.0", {}, []).read_text()
    assert "| microwave | 7 | 5 |" in text and "| kettle | 3 | 1 |" in text
    plain = write_report(tmp_path, METRICS, "vqbet eval", "0.1.0", {}, []).read_text()
    assert "## Tasks" not in plain
