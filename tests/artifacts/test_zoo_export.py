"""`export_run` (`vqbet zoo add`) packs the run's training data side beside the model."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from vqbet_cli.artifacts.zoo import zoo_root
from vqbet_cli.artifacts.zoo_export import export_run
from vqbet_cli.artifacts.zoo_verify import verify_model


def _demos(path: Path, episodes: int, seed: int = 0) -> str:
    from vqbet_cli.collect.episodes import collect_episodes
    from vqbet_cli.data.store import EpisodeStore

    collect_episodes("blockpush", path, episodes, seed=seed)
    return EpisodeStore.open(path).fingerprint()


def fake_run(tmp_path: Path, data: Path, fingerprint: str) -> Path:
    """A finished run without the training: zoo:blockpush's artefacts, recorded as trained
    on `data` (the manifests' content hashes are those of the same files)."""
    from vqbet_cli.artifacts.files import read_manifest, write_manifest

    run = tmp_path / "run"
    for stage in ("tokenizer", "policy"):
        shutil.copytree(zoo_root() / "blockpush" / stage, run / stage)
    policy = read_manifest(run / "policy", "policy")
    keep = {k: policy[k] for k in ("tokenizer_hash", "step") if k in policy}
    recorded = {"data": str(data), "data_fingerprint": fingerprint}
    write_manifest(run / "policy", "policy", {**keep, **recorded})
    write_manifest(run, "run", {"tokenizer_hash": keep["tokenizer_hash"], **recorded})
    return run


def _export(run: Path, dest: Path, notes: list[str], force: bool = False) -> dict:
    return export_run(
        run,
        dest,
        name="tiny",
        description="",
        commands=[],
        evals=[],
        force=force,
        note=notes.append,
    )


def test_the_training_data_side_is_packed_with_its_manifest(tmp_path: Path) -> None:
    fingerprint = _demos(tmp_path / "demos.zarr", 4)
    run = fake_run(tmp_path, tmp_path / "demos.zarr", fingerprint)
    notes: list[str] = []
    card = _export(run, tmp_path / "zoo" / "tiny", notes)
    side = tmp_path / "zoo" / "tiny" / "data_side"
    assert notes == [f"packed the outcomes of its training data (4 episodes) into {side}"]
    manifest = json.loads((side / "manifest.json").read_text())
    assert manifest["kind"] == "data-side"
    assert set(manifest["files"]) == {"outcomes.json", "trajectories.safetensors"}
    assert (manifest["env"], manifest["fingerprint"]) == ("blockpush", card["data_fingerprint"])
    outcomes = json.loads((side / "outcomes.json").read_text())
    assert (outcomes["env"], outcomes["data"]) == ("blockpush", str(tmp_path / "demos.zarr"))
    assert len(outcomes["labels"]) == 4
    checks = {check.folder: check for check in verify_model(tmp_path / "zoo" / "tiny")}
    assert checks["data_side"].files == 2 and checks["data_side"].ok


def test_without_its_data_a_model_is_packed_without_a_data_side(tmp_path: Path) -> None:
    fingerprint = _demos(tmp_path / "demos.zarr", 2)
    run = fake_run(tmp_path, tmp_path / "demos.zarr", fingerprint)
    dest = tmp_path / "zoo" / "tiny"
    _export(run, dest, [])
    shutil.rmtree(tmp_path / "demos.zarr")
    notes: list[str] = []
    _export(run, dest, notes, force=True)  # the same data: its side is kept
    assert (dest / "data_side").is_dir()
    assert notes[-1].endswith(
        f"the data side already in {dest / 'data_side'} is of that data and is kept"
    )
    # Another run's data: the side left behind is not this model's.
    other = _demos(tmp_path / "other.zarr", 2, seed=3)
    shutil.rmtree(tmp_path / "other.zarr")
    shutil.rmtree(run)
    run = fake_run(tmp_path, tmp_path / "other.zarr", other)
    _export(run, dest, notes, force=True)
    assert not (dest / "data_side").exists()
    assert notes[-1] == (
        f"note: its training data ({tmp_path / 'other.zarr'}) is not here, so no data side is "
        f"packed; `vqbet zoo add-data-side {dest} --data STORE` adds one"
    )


def test_changed_data_is_not_packed(tmp_path: Path) -> None:
    _demos(tmp_path / "demos.zarr", 2)
    run = fake_run(tmp_path, tmp_path / "demos.zarr", "0" * 64)
    notes: list[str] = []
    _export(run, tmp_path / "zoo" / "tiny", notes)
    assert not (tmp_path / "zoo" / "tiny" / "data_side").exists()
    assert "is not the data the model was trained on" in notes[-1]


@pytest.mark.parametrize("change", ["fingerprint", "env"])
def test_verify_refuses_a_side_of_other_data_or_another_env(change: str, tmp_path: Path) -> None:
    from vqbet_cli.artifacts.files import read_manifest, write_manifest

    fingerprint = _demos(tmp_path / "demos.zarr", 2)
    dest = tmp_path / "zoo" / "tiny"
    _export(fake_run(tmp_path, tmp_path / "demos.zarr", fingerprint), dest, [])
    # Changed and hashed again: its manifest holds, but it is not this model's data side.
    outcomes = json.loads((dest / "data_side" / "outcomes.json").read_text())
    outcomes[change] = "pusht" if change == "env" else "1" * 64
    (dest / "data_side" / "outcomes.json").write_text(json.dumps(outcomes))
    manifest = read_manifest(dest / "data_side", "data-side", verify=False)
    write_manifest(
        dest / "data_side", "data-side", {k: manifest[k] for k in ("env", "fingerprint")}
    )
    (check,) = [c for c in verify_model(dest) if c.folder == "data_side"]
    expected = {
        "fingerprint": f"packed from data 111111111111, not the policy's training data "
        f"({fingerprint[:12]})",
        "env": "packed for pusht, not the model's blockpush",
    }
    assert check.problems == [expected[change]]
