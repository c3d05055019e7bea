"""A zoo model carries its training data's side: `vqbet zoo add` packs it, `vqbet zoo
add-data-side` adds it to a model packed without it, and `vqbet eval` compares with it
where the data is not."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from vqbet_cli.artifacts.zoo import zoo_root


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_queue) -> Path:
    monkeypatch.chdir(tmp_path)
    run_queue(1)  # an idle machine: no note on busy cores before the lines checked
    return tmp_path


def test_a_packed_tiny_run_is_compared_with_its_data_where_the_data_is_not(
    cli, base_run: Path, run_queue
) -> None:
    from vqbet_cli.collect.episodes import collect_episodes

    run_queue(1)
    result = cli("zoo", "add", base_run, "--name", "tiny", "--out", "zoo-tiny")
    assert result.code == 0, result.stderr
    assert "packed the outcomes of its training data (6 episodes) into zoo-tiny/data_side" in (
        result.stderr
    )
    manifest = json.loads(Path("zoo-tiny/data_side/manifest.json").read_text())
    assert set(manifest["files"]) == {"outcomes.json", "trajectories.safetensors"}
    Path("demos.zarr").rename("elsewhere.zarr")  # the training data is not here any more
    result = cli("eval", "--policy", "zoo-tiny", "--env", "blockpush", "--episodes", 2, "--json")
    assert result.code == 0, result.stderr
    shown = json.loads(result.stdout)
    assert sum(shown["data_outcomes"].values()) == 6 and shown["data_entropy_bits"] >= 0
    assert shown["data"] == str(Path("zoo-tiny") / "data_side")
    assert (
        "note: the training data (demos.zarr) is not here; comparing with the outcome "
        "distribution packed with the model (6 episodes of demos.zarr)\n"
    ) in result.stderr
    (folder,) = Path("zoo-tiny/eval").iterdir()
    assert (folder / "data_vs_policy.png").is_file()
    # --data still names the store compared with.
    collect_episodes("blockpush", Path("other.zarr"), 3, seed=7)
    args = ("eval", "--policy", "zoo-tiny", "--env", "blockpush", "--episodes", 2, "--no-plots")
    result = cli(*args, "--data", "other.zarr", "--json")
    assert result.code == 0, result.stderr
    shown = json.loads(result.stdout)
    assert sum(shown["data_outcomes"].values()) == 3 and shown["data"] == "other.zarr"
    assert "packed" not in result.stderr


def _blockpush_model(root: Path, data: str, fingerprint: str) -> Path:
    """zoo:blockpush copied to `root`, its policy recorded as trained on `data` (the same
    files, so the same content hash)."""
    from vqbet_cli.artifacts.files import read_manifest, write_manifest

    shutil.copytree(zoo_root() / "blockpush", root, ignore=shutil.ignore_patterns("data_side"))
    policy = read_manifest(root / "policy", "policy")
    keep = {k: v for k, v in policy.items() if k in ("tokenizer_hash", "step")}
    write_manifest(
        root / "policy", "policy", {**keep, "data": data, "data_fingerprint": fingerprint}
    )
    return root


def test_add_data_side_refuses_other_data_in_one_line(cli, in_tmp: Path) -> None:
    from vqbet_cli.collect.episodes import collect_episodes

    collect_episodes("blockpush", in_tmp / "demos.zarr", 2, seed=0)
    model = _blockpush_model(in_tmp / "model", "runs/data/blockpush.zarr", "ab" * 32)
    result = cli("zoo", "add-data-side", model, "--data", "demos.zarr")
    assert result.code == 3 and result.stdout == ""
    assert result.stderr.startswith("error: demos.zarr is not the data the model was trained on")
    assert result.stderr.endswith(f", the model's {'ab' * 6})\n")
    assert result.stderr.count("\n") == 1
    assert not (model / "data_side").exists()


def test_add_data_side_then_eval_and_a_changed_file_refused(cli, in_tmp: Path) -> None:
    from vqbet_cli.collect.episodes import collect_episodes
    from vqbet_cli.data.store import EpisodeStore

    collect_episodes("blockpush", in_tmp / "demos.zarr", 3, seed=0)
    fingerprint = EpisodeStore.open(in_tmp / "demos.zarr").fingerprint()
    model = _blockpush_model(in_tmp / "model", "gone/demos.zarr", fingerprint)
    result = cli("zoo", "add-data-side", model, "--data", "demos.zarr")
    assert result.code == 0, result.stderr
    assert result.stdout == (
        f"wrote {model / 'data_side'}: the outcomes of 3 episodes of blockpush data "
        f"(fingerprint {fingerprint[:12]})\n"
    )
    again = cli("zoo", "add-data-side", model, "--data", "demos.zarr")
    assert again.code == 5 and "pass --force" in again.stderr
    args = ("eval", "--policy", model, "--episodes", 2, "--no-plots", "--json")
    result = cli(*args)
    assert result.code == 0, result.stderr
    assert sum(json.loads(result.stdout)["data_outcomes"].values()) == 3
    trajectories = model / "data_side" / "trajectories.safetensors"
    data = bytearray(trajectories.read_bytes())
    data[-1] ^= 0x01
    trajectories.write_bytes(bytes(data))
    result = cli(*args)
    assert result.code == 4
    assert result.stderr.endswith(
        "data_side: trajectories.safetensors is corrupt or modified (its sha256 does not match "
        "the manifest)\n"
    )
