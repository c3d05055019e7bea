"""Goal-conditioned runs through the command line: trained and recorded, and refused in one
line by the commands that cannot command goals yet."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_queue) -> Path:
    monkeypatch.chdir(tmp_path)
    run_queue(1)  # an idle machine: no note on busy cores before the one-line errors
    return tmp_path


@pytest.fixture
def goal_run(cli, in_tmp: Path, tiny_data: Path, tiny_config: Path) -> Path:
    args = ["--data", tiny_data, "--run", "runs/goal", "--config", tiny_config]
    result = cli("train", *args, "--device", "cpu", "--goal-window", "2")
    assert result.code == 0, result.stderr
    return Path("runs/goal")


def test_train_goal_window_records_the_goal_spec(goal_run: Path) -> None:
    manifest = json.loads((goal_run / "policy" / "manifest.json").read_text())
    assert manifest["goal"] == {"window": 2, "source": "final"}
    assert "goal:\n  window: 2\n  source: final\n" in (goal_run / "config.yaml").read_text()


@pytest.mark.parametrize(
    "command",
    [
        ["eval", "--episodes", "1", "--no-plots"],
        ["rollout", "--episodes", "1", "--out", "rolled.zarr"],
        ["deploy", "--robot", "sim:pusht", "--episodes", "1"],
    ],
)
def test_commands_without_goals_refuse_a_goal_conditioned_policy(
    cli, goal_run: Path, command: list[str]
) -> None:
    source = ["--run", goal_run] if command[0] != "deploy" else ["--policy", goal_run]
    result = cli(*command, *source)
    assert result.code != 0
    (line,) = result.stderr.strip().splitlines()
    assert "goal-conditioned (a goal of 2 observations)" in line
    assert "not available yet" in line
    assert not (goal_run / "eval").exists() and not Path("rolled.zarr").exists()


def test_eval_every_with_a_goal_is_refused_before_anything_is_written(
    cli, in_tmp: Path, tiny_data: Path, tiny_config: Path
) -> None:
    args = ["--data", tiny_data, "--run", "runs/g", "--config", tiny_config, "--device", "cpu"]
    result = cli("train", *args, "--goal-window", "2", "--eval-every", "10")
    assert result.code != 0
    (line,) = result.stderr.strip().splitlines()
    assert "--eval-every" in line and "commanded goals" in line
    assert not Path("runs/g/tokenizer").exists() and not Path("runs/g/policy").exists()


def test_a_bad_goal_source_is_refused_in_one_line(
    cli, in_tmp: Path, tiny_data: Path, tiny_config: Path
) -> None:
    args = ["--data", tiny_data, "--run", "runs/g", "--config", tiny_config]
    result = cli("train", *args, "--goal-window", "2", "--goal-source", "past")
    assert result.code == 2
    (line,) = result.stderr.strip().splitlines()
    assert "GoalConfig.source must be one of final, future" in line
