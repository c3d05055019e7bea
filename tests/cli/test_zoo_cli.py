"""The zoo listing's one-line summary of each model, and `vqbet zoo verify`."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from vqbet_cli.artifacts.zoo import zoo_root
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


# ----- vqbet zoo verify ---------------------------------------------------------------------


@pytest.fixture
def zoo_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """zoo:pusht copied into a zoo of its own in `tmp_path`, which `zoo:` names resolve to."""
    import vqbet_cli.artifacts.zoo as policy_module

    root = tmp_path / "zoo"
    shutil.copytree(zoo_root() / "pusht", root / "pusht")
    monkeypatch.setattr(policy_module, "zoo_root", lambda: root)
    return root / "pusht"


def _flip_last_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))


def test_the_shipped_zoo_verifies(cli) -> None:
    result = cli("zoo", "verify")
    assert result.code == 0, result.stderr
    assert result.stderr == ""
    for name in ("pusht", "blockpush", "kitchen"):
        assert f"zoo:{name}" in result.stdout
    report = json.loads(cli("zoo", "verify", "--json").stdout)
    assert report["ok"] and {m["name"] for m in report["models"]} >= {"pusht", "kitchen"}
    folders = {c["folder"] for c in report["models"][0]["folders"]}
    assert folders >= {"tokenizer", "policy", "card.json", "eval"}


def test_a_corrupted_byte_fails_with_one_error_line(cli, zoo_copy: Path) -> None:
    _flip_last_byte(zoo_copy / "policy" / "weights.safetensors")
    result = cli("zoo", "verify", "zoo:pusht")
    assert result.code == 4
    assert result.stderr == (
        "error: 1 problem in zoo:pusht; the first: zoo:pusht policy: weights.safetensors "
        "is corrupt or modified (its sha256 does not match the manifest)\n"
    )
    assert "does not match the manifest" in result.stdout  # the table says it too


def test_a_missing_file_is_named_per_folder_in_json(cli, zoo_copy: Path) -> None:
    (zoo_copy / "tokenizer" / "normalizer.safetensors").unlink()
    result = cli("zoo", "verify", "--json")
    assert result.code == 4 and result.stderr.startswith("error: 1 problem in zoo:pusht")
    (model,) = json.loads(result.stdout)["models"]
    by_folder = {c["folder"]: c for c in model["folders"]}
    assert by_folder["tokenizer"]["problems"] == ["normalizer.safetensors is missing"]
    assert by_folder["policy"]["ok"] and by_folder["card.json"]["ok"] and by_folder["eval"]["ok"]


def test_files_outside_the_manifest(cli, zoo_copy: Path) -> None:
    # Hidden files and files beside the artefact folders are fine; an artefact folder's
    # unlisted file is not (write_manifest lists every file of it).
    (zoo_copy / "README.md").write_text("notes")
    (zoo_copy / "policy" / ".DS_Store").write_text("")
    assert cli("zoo", "verify", "pusht").code == 0
    (zoo_copy / "policy" / "extra.safetensors").write_bytes(b"x")
    result = cli("zoo", "verify", "pusht")
    assert result.code == 4
    assert result.stderr.endswith("policy: extra.safetensors is not in the manifest\n")


def test_a_card_or_an_evaluation_of_another_policy_fails(cli, zoo_copy: Path) -> None:
    card = json.loads((zoo_copy / "card.json").read_text())
    card["policy_hash"] = "0" * 64
    (zoo_copy / "card.json").write_text(json.dumps(card))
    evaluation = next((zoo_copy / "eval").glob("*.json"))
    record = json.loads(evaluation.read_text())
    record["policy_hash"] = "1" * 64
    evaluation.write_text(json.dumps(record))
    shipped = json.loads((zoo_copy / "policy" / "manifest.json").read_text())["content_hash"]
    result = cli("zoo", "verify", "--json")
    assert result.code == 4 and result.stderr.startswith("error: 2 problems in zoo:pusht")
    problems = {
        c["folder"]: c["problems"] for c in json.loads(result.stdout)["models"][0]["folders"]
    }
    assert problems["card.json"] == [
        f"names policy 000000000000, but the shipped policy is {shipped[:12]}"
    ]
    assert problems["eval"] == [
        f"{evaluation.name} evaluated policy 111111111111, not the shipped one ({shipped[:12]})"
    ]


def test_a_model_without_its_policy_folder(cli, zoo_copy: Path) -> None:
    shutil.rmtree(zoo_copy / "policy")
    result = cli("zoo", "verify", "pusht")
    assert result.code == 4
    assert result.stderr.endswith("zoo:pusht policy: policy/ is missing\n")


def test_an_unknown_model_is_a_usage_error_naming_the_known(cli, zoo_copy: Path) -> None:
    result = cli("zoo", "verify", "nope")
    assert (result.code, result.stderr) == (2, "error: unknown zoo model 'nope' (known: pusht)\n")


def test_zoo_add_on_a_full_disk_names_the_file_it_was_writing(
    cli, zoo_copy: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno
    import os

    from vqbet_cli.artifacts.files import write_manifest

    run = tmp_path / "run"
    for stage in ("tokenizer", "policy"):
        shutil.copytree(zoo_copy / stage, run / stage)
    tokenizer = json.loads((run / "tokenizer" / "manifest.json").read_text())
    write_manifest(run, "run", {"tokenizer_hash": tokenizer["content_hash"]})

    def disk_full(*_: object) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")  # as the kernel's sendfile

    monkeypatch.setattr(os, "sendfile", disk_full)
    dest = tmp_path / "zoo-new"
    result = cli("zoo", "add", run, "--name", "new", "--out", dest)
    assert result.code == 74
    # copytree gathers the failure into a shutil.Error; the line names the file written.
    written = result.stderr.removeprefix("error: ").removesuffix(": No space left on device\n")
    assert Path(written).parent == dest / "tokenizer"
    assert not (dest / "tokenizer").exists()
