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


# ----- the data side packed with a model (evaluate/packed_data.py) ---------------------------


@pytest.fixture
def packed_model(tmp_path: Path):
    """A model folder whose data side is packed from 4 BlockPush demos, and the policy info
    load_policy gives for it once the demos are gone."""
    from vqbet_cli.collect.episodes import collect_episodes
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.evaluate.packed_data import write_data_side

    collect_episodes("blockpush", tmp_path / "demos.zarr", 4, seed=0)
    fingerprint = EpisodeStore.open(tmp_path / "demos.zarr").fingerprint()
    model = tmp_path / "model"
    write_data_side(model, tmp_path / "demos.zarr", "blockpush", "runs/demos.zarr", fingerprint)
    info = {"path": str(model), "data": "runs/demos.zarr", "data_fingerprint": fingerprint}
    return model, info


def test_without_the_data_the_side_packed_with_the_model_is_compared(packed_model) -> None:
    model, info = packed_model
    notes: list[str] = []
    side = find_data_side(None, info, "blockpush", notes.append)
    assert side is not None and len(side.labels) == 4 and len(side.trajectories) == 4
    assert side.path == str(model / "data_side") and side.fingerprint == info["data_fingerprint"]
    assert notes == [
        "note: the training data (runs/demos.zarr) is not here; comparing with the outcome "
        "distribution packed with the model (4 episodes of runs/demos.zarr)"
    ]


def test_the_data_named_is_compared_rather_than_the_packed(packed_model, tmp_path: Path) -> None:
    from vqbet_cli.collect.episodes import collect_episodes

    _, info = packed_model
    collect_episodes("blockpush", tmp_path / "other.zarr", 3, seed=5)
    notes: list[str] = []
    side = find_data_side(tmp_path / "other.zarr", info, "blockpush", notes.append)
    assert side is not None and side.path == str(tmp_path / "other.zarr")
    assert len(side.labels) == 3 and notes == []


def test_changed_training_data_gives_way_to_the_packed(packed_model, tmp_path: Path) -> None:
    from vqbet_cli.collect.episodes import collect_episodes

    _, info = packed_model
    collect_episodes("blockpush", tmp_path / "changed.zarr", 2, seed=9)
    notes: list[str] = []
    side = find_data_side(
        None, {**info, "data": str(tmp_path / "changed.zarr")}, "blockpush", notes.append
    )
    assert side is not None and len(side.labels) == 4
    assert notes[-1].startswith(f"note: {tmp_path / 'changed.zarr'} changed since training;")


def test_a_side_packed_for_another_env_or_other_data_is_not_used(packed_model) -> None:
    _, info = packed_model
    notes: list[str] = []
    assert find_data_side(None, info, "pusht", notes.append) is None
    assert notes[-1].endswith(
        "the outcomes packed with the model are of blockpush, not pusht; pass --data to "
        "compare outcomes with a store"
    )
    assert (
        find_data_side(None, {**info, "data_fingerprint": "0" * 64}, "blockpush", notes.append)
        is None
    )
    assert "are of other data than the policy was trained on" in notes[-1]
    assert len(notes) == 2


def test_a_changed_packed_side_is_refused(packed_model) -> None:
    from vqbet_cli.errors import ArtifactError

    model, info = packed_model
    outcomes = model / "data_side" / "outcomes.json"
    packed = json.loads(outcomes.read_text())
    packed["labels"] = ["p2_reached"] * len(packed["labels"])
    outcomes.write_text(json.dumps(packed))
    with pytest.raises(ArtifactError, match="outcomes.json is corrupt or modified"):
        find_data_side(None, info, "blockpush", lambda _: None)
