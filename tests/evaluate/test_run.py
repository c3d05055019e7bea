"""`evaluate_policy`, the one evaluation every command runs."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.evaluate.rollouts import run_episodes, summarise
from vqbet_cli.evaluate.run import EvalOptions, evaluate_policy, find_data_side


@pytest.fixture(scope="module")
def blockpush_policy():
    return load_policy("zoo:blockpush")


def test_without_a_folder_it_only_rolls_out_and_summarises(
    blockpush_policy, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = evaluate_policy(blockpush_policy, "blockpush", EvalOptions(2, 700))
    seeds = [700, 701]
    assert result.folder is None and list(tmp_path.iterdir()) == []
    assert [e.seed for e in result.episodes] == seeds
    assert all(not e.obs for e in result.episodes)  # nothing recorded without plots to draw
    assert result.summary == summarise(
        "blockpush", seeds, run_episodes(blockpush_policy, "blockpush", seeds)
    )
    metrics = result.metrics
    assert {k: metrics[k] for k in result.summary} == result.summary
    assert metrics["data"] is None and "latency_ms_p50" not in metrics
    assert metrics["per_episode"] == [e.summary() for e in result.episodes]


def test_with_a_folder_it_writes_what_vqbet_eval_writes(blockpush_policy, tmp_path: Path) -> None:
    from vqbet_cli.collect.episodes import collect_episodes

    demos = collect_episodes("blockpush", tmp_path / "demos.zarr", 4, seed=0)
    assert demos.episodes == 4
    options = EvalOptions(
        2,
        700,
        data=tmp_path / "demos.zarr",
        latency=True,
        out=tmp_path / "eval",
        checkpoint=7,
        command="vqbet eval --here",
    )
    seen: list[tuple[int, int]] = []
    result = evaluate_policy(
        blockpush_policy, "blockpush", options, progress=lambda d, t: seen.append((d, t))
    )
    folder = result.folder
    assert folder is not None and folder.parent == tmp_path / "eval"
    assert re.fullmatch(r"blockpush-step7-seed700-n2-\d{8}-\d{6}", folder.name)
    assert {p.name for p in folder.iterdir()} == {
        "metrics.json",
        "report.md",
        "trajectories.png",
        "data_vs_policy.png",
        "scores.png",
    }
    written = json.loads((folder / "metrics.json").read_text())
    assert written == json.loads(json.dumps(result.metrics))
    assert sum(written["data_outcomes"].values()) == 4
    assert written["data"] == str(tmp_path / "demos.zarr")
    assert written["latency_ms_p50"] > 0 and written["command"] == "vqbet eval --here"
    assert "Command: `vqbet eval --here`" in (folder / "report.md").read_text()
    assert seen[-1] == (2, 2)
    # The rollouts are those of an evaluation that writes nothing.
    plain = evaluate_policy(blockpush_policy, "blockpush", EvalOptions(2, 700))
    assert plain.summary == {k: v for k, v in result.summary.items() if not k.startswith("data")}


def test_the_training_data_is_compared_only_where_it_is_and_unchanged(tmp_path: Path) -> None:
    from vqbet_cli.collect.episodes import collect_episodes
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.errors import DataError

    notes: list[str] = []
    assert (
        find_data_side(None, {"data": str(tmp_path / "gone.zarr")}, "blockpush", notes.append)
        is None
    )
    assert "is not here; pass --data" in notes[-1]
    collect_episodes("blockpush", tmp_path / "demos.zarr", 2, seed=0)
    info = {"data": str(tmp_path / "demos.zarr"), "data_fingerprint": "another"}
    assert find_data_side(None, info, "blockpush", notes.append) is None
    assert "changed since training" in notes[-1]
    info["data_fingerprint"] = EpisodeStore.open(tmp_path / "demos.zarr").fingerprint()
    side = find_data_side(None, info, "blockpush", notes.append)
    assert side is not None and len(side.labels) == 2 and len(notes) == 2
    with pytest.raises(DataError, match="no such episode store"):
        find_data_side(tmp_path / "nowhere.zarr", info, "blockpush")


def test_evaluations_of_the_same_second_get_folders_of_their_own(tmp_path) -> None:
    from vqbet_cli.evaluate.run import claim_folder

    first = claim_folder(tmp_path / "eval", "pusht-seed1-n2-20261221-110155")
    (first / "metrics.json").write_text("{}")
    second = claim_folder(tmp_path / "eval", "pusht-seed1-n2-20261221-110155")
    assert second.name == "pusht-seed1-n2-20261221-110155-2" and second.is_dir()
    assert (first / "metrics.json").read_text() == "{}"  # the first one's results kept
    assert claim_folder(tmp_path / "eval", first.name).name.endswith("-3")
