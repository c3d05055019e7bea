"""`vqbet quickstart` end to end, shrunk to seconds (the real defaults are timed in
docs/results.md); and `vqbet data collect` on BlockPush from the command line."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.train.conftest import TINY_CONFIG
from vqbet_cli.data.store import EpisodeStore


@pytest.fixture
def tiny_plan(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import vqbet_cli.cli.quickstart as quickstart

    recipe = tmp_path / "tiny.yaml"
    recipe.write_text(TINY_CONFIG.replace("chunk: 2", "chunk: 1"))
    monkeypatch.setattr(quickstart, "QUICK", {"episodes": 8, "recipe": "tiny", "eval_episodes": 3})
    monkeypatch.setattr("vqbet_cli.recipes.recipe_path", lambda name: recipe)


def test_quickstart_writes_every_artefact_and_the_table(cli, tmp_path: Path, tiny_plan) -> None:
    dest = tmp_path / "qs"
    result = cli("quickstart", "--out", dest, "--workers", "1", "--device", "cpu")
    assert result.code == 0, result.stderr
    assert "BlockPush: which block went where first" in result.stdout
    summary = json.loads((dest / "summary.json").read_text())
    assert summary["demos"]["episodes"] == 8
    assert sum(summary["demo_mode_counts"]) == 8  # the oracle succeeds in every demo
    assert 0.0 <= summary["p2"]["mean"] <= summary["p1"]["mean"] <= 1.0
    assert sum(summary["policy_mode_counts"]) == round(summary["p2"]["mean"] * 3)
    for key in ("data", "run", "eval", "report"):
        assert Path(summary[key]).exists()
    assert (dest / "run" / "policy" / "manifest.json").exists()
    # The evaluation is written as `vqbet eval` writes it, the demos as its data, and the
    # output says where the report is.
    folder = Path(summary["report"]).parent
    assert folder == Path(summary["eval"]).parent and folder.parent == dest / "run" / "eval"
    assert re.fullmatch(r"blockpush-seed100000-n3-\d{8}-\d{6}", folder.name)
    assert {p.name for p in folder.iterdir()} == {
        "metrics.json",
        "report.md",
        "trajectories.png",
        "data_vs_policy.png",
        "scores.png",
    }
    metrics = json.loads((folder / "metrics.json").read_text())
    assert sum(metrics["data_outcomes"].values()) == 8 and metrics["data"] == summary["data"]
    assert metrics["mode_counts"] == summary["policy_mode_counts"]
    assert metrics["latency_ms_p50"] > 0 and metrics["command"].startswith("vqbet")
    report = (folder / "report.md").read_text()
    assert "![trajectories](trajectories.png)" in report and metrics["policy_hash"] in report
    assert str(folder / "report.md") in result.stdout
    # A second quickstart into the same folder needs --force and changes nothing without it.
    before = (dest / "summary.json").read_text()
    again = cli("quickstart", "--out", dest, "--workers", "1")
    assert again.code == 5 and again.stderr.count("\n") == 1
    assert (dest / "summary.json").read_text() == before


def test_collect_command_on_blockpush(cli, tmp_path: Path) -> None:
    out = tmp_path / "bp.zarr"
    result = cli("data", "collect", "--env", "blockpush", "--episodes", "6", "--out", out, "--json")
    assert result.code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["episodes"] == 6 and summary["success_rate"] == 1.0
    assert cli("data", "validate", out).code == 0
    store = EpisodeStore.open(out)
    assert store.env == "blockpush" and store.fps == 10
    assert (store.meta("mode") == store.meta("env_mode")).all()
    assert store.read("obs").shape[1] == 16 and store.read("action").shape[1] == 2
    refused = cli("data", "collect", "--env", "blockpush", "--episodes", "2", "--out", out)
    assert refused.code == 5
    assert EpisodeStore.open(out).n_episodes == 6
    no_expert = cli("data", "collect", "--env", "pusht", "--episodes", "2", "--out", tmp_path / "p")
    assert no_expert.code == 69 and "no scripted expert" in no_expert.stderr
