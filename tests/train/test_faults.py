"""Training under faults: what a kill can leave at any moment, and resuming from it.

A SIGKILL can stop a training between any two instructions: in a log line, a checkpoint's
write, its pruning, the final artefacts. These tests leave each of those behind, then
resume; the SIGKILL-and-resume test does it for real with the command line in a
subprocess (benchmarks/reliability/kill_resume.py does it at many random moments).
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import torch

from tests.train.conftest import TINY_CONFIG, interrupt_after_checkpoint, make_store
from vqbet_cli.artifacts import checkpoint as checkpoint_module
from vqbet_cli.artifacts.checkpoint import latest_checkpoint, recover_checkpoints, remove_checkpoint
from vqbet_cli.artifacts.files import load_tensors
from vqbet_cli.artifacts.logs import last_logged_metrics, read_log, trim_log
from vqbet_cli.artifacts.runs import recover_interrupted_writes
from vqbet_cli.errors import ArtifactError

REPO = Path(__file__).resolve().parents[2]


def _checkpoint(folder: Path, step: int, files: tuple[str, ...] | None = None) -> Path:
    """A stand-in checkpoint folder holding `files` (default: all a checkpoint holds)."""
    path = folder / f"step_{step:07d}"
    path.mkdir(parents=True)
    for name in files if files is not None else checkpoint_module.CHECKPOINT_FILES:
        (path / name).write_text(str(step))
    return path


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_tensors(run / "policy" / "weights.safetensors")


def _assert_same_weights(a: Path, b: Path) -> None:
    first, second = _weights(a), _weights(b)
    assert first.keys() == second.keys()
    for key, value in first.items():
        assert torch.equal(value, second[key]), key


# ----- the log ------------------------------------------------------------------------------
def test_a_log_line_cut_off_by_a_kill_is_dropped(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    lines = [json.dumps({"step": s, "loss": s / 10}) for s in (5, 10, 15)]
    log.write_bytes(("\n".join(lines) + "\n" + '{"step": 20, "lo').encode())
    assert [r["step"] for r in read_log(log)] == [5, 10, 15]
    assert last_logged_metrics(log) == {"loss": 1.5}
    trim_log(log, 10)
    assert log.read_text() == "\n".join(lines[:2]) + "\n"
    # Cut inside a multi-byte character, too.
    log.write_bytes(lines[0].encode() + b'\n{"step": 10, "note": "\xc3')
    trim_log(log, 100)
    assert log.read_text() == lines[0] + "\n"


def test_a_damaged_line_before_the_last_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    log.write_text('{"step": 5}\n{"ste\n{"step": 15}\n')
    with pytest.raises(ArtifactError, match="line 2 is not JSON"):
        trim_log(log, 10)


# ----- checkpoints --------------------------------------------------------------------------
@pytest.fixture
def folder(tmp_path: Path) -> Path:
    """An empty folder of its own (tmp_path also holds the test's fake /proc/loadavg)."""
    path = tmp_path / "folder"
    path.mkdir()
    return path


def test_only_complete_checkpoints_are_resumed_from(folder: Path) -> None:
    _checkpoint(folder, 10)
    _checkpoint(folder, 20, files=("state.json",))  # half-deleted by an older version
    (folder / ".step_0000030.abcd1234.partial").mkdir()  # its write was cut off
    assert latest_checkpoint(folder) == folder / "step_0000010"
    recover_checkpoints(folder)
    assert [p.name for p in folder.iterdir()] == ["step_0000010"]


def test_a_checkpoint_cut_off_between_its_renames_is_restored(folder: Path) -> None:
    # replace_path had renamed step 20 to its backup; the new step 20 never landed.
    _checkpoint(folder, 10)
    backup = _checkpoint(folder, 20).rename(folder / ".step_0000020.old-4242")
    new = folder / ".step_0000020.x1y2z3w4.partial"
    new.mkdir()
    recover_checkpoints(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["step_0000010", "step_0000020"]
    assert latest_checkpoint(folder) == folder / "step_0000020"
    # Once the replacement is in place, a backup left behind is only deleted.
    _checkpoint(folder, 30)
    (backup.parent / ".step_0000030.old-4243").mkdir()
    recover_checkpoints(folder)
    assert not any(p.name.startswith(".") for p in folder.iterdir())


def test_pruning_cut_off_midway_leaves_no_half_checkpoint(
    folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    old = _checkpoint(folder, 10)
    _checkpoint(folder, 20)
    real_rmtree = shutil.rmtree

    def killed_midway(path: Path, ignore_errors: bool = False) -> None:
        if Path(path).exists():  # one file gone, then the process dies
            next(Path(path).iterdir()).unlink()
            raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint_module.shutil, "rmtree", killed_midway)
    with pytest.raises(KeyboardInterrupt):
        remove_checkpoint(old)
    monkeypatch.setattr(checkpoint_module.shutil, "rmtree", real_rmtree)
    steps = [p for p in folder.iterdir() if p.name.startswith("step_")]
    assert all(checkpoint_module.is_complete(p) for p in steps)
    recover_checkpoints(folder)
    assert [p.name for p in folder.iterdir()] == ["step_0000020"]


def test_temporaries_and_backups_of_artefact_files_are_tidied(folder: Path) -> None:
    (folder / "weights.safetensors").write_text("new")
    (folder / ".weights.safetensors.ab12cd34.tmp").write_text("half")
    (folder / ".best.ab12cd34.partial").mkdir()
    (folder / ".best.old-77").mkdir()  # policy/best/, renamed away, never replaced
    (folder / ".best.old-77" / "manifest.json").write_text("{}")
    (folder / ".weights.safetensors.old-78").write_text("old")  # replaced: a leftover
    (folder / ".keep-me").write_text("not ours")
    recover_interrupted_writes(folder)
    names = sorted(p.name for p in folder.iterdir())
    assert names == [".keep-me", "best", "weights.safetensors"]
    assert (folder / "weights.safetensors").read_text() == "new"
    assert (folder / "best" / "manifest.json").exists()


# ----- resuming from a kill's leftovers -----------------------------------------------------
def _train(cli, *args: Any) -> Any:
    result = cli("train", *args, "--device", "cpu")
    assert result.code == 0, result.stderr
    return result


def test_resuming_over_a_kills_leftovers_gives_the_uninterrupted_weights(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    _train(cli, "--data", tiny_data, "--run", whole, "--config", tiny_config)
    interrupt_after_checkpoint(monkeypatch, 10)
    result = cli("train", "--data", tiny_data, "--run", parts, "--config", tiny_config)
    assert result.code == 130, result.stderr
    policy = parts / "policy"
    # What a kill in the next steps could have left: half a checkpoint, a cut-off log line,
    # half a weights file, half a best policy.
    half = policy / "checkpoints" / ".step_0000020.q9w8e7r6.partial"
    half.mkdir()
    (half / "model.safetensors").write_bytes(b"\0" * 10)
    with open(policy / "log.jsonl", "a") as log:
        log.write('{"step": 15, "lr": 0.00')
    (policy / ".weights.safetensors.a1b2c3d4.tmp").write_bytes(b"\0" * 10)
    (policy / ".best.a1b2c3d4.partial").mkdir()
    _train(cli, "--run", parts, "--resume")
    _assert_same_weights(whole, parts)
    hidden = {
        folder.name: sorted(p.name for p in folder.iterdir() if p.name.startswith("."))
        for folder in (parts, policy, policy / "checkpoints")
    }
    assert hidden == {"parts": [".lock"], "policy": [], "checkpoints": []}
    assert [r["step"] for r in read_log(policy / "log.jsonl")] == [5, 10, 15, 20]


def test_a_resumed_run_with_no_step_left_reports_the_last_logged_loss(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = tmp_path / "run"
    first = _train(cli, "--data", tiny_data, "--run", run, "--config", tiny_config)
    loss = read_log(run / "policy" / "log.jsonl")[-1]["loss"]
    assert f"final loss {loss:.4f}" in first.stdout
    # As a kill after the last checkpoint and before the policy was written leaves it.
    (run / "policy" / "manifest.json").unlink()
    again = _train(cli, "--run", run, "--resume")
    assert f"final loss {loss:.4f}" in again.stdout and "nan" not in again.stdout
    summary = json.loads((run / "last_train.json").read_text())["policy"]
    assert summary["final"]["loss"] == loss
    assert json.loads((run / "policy" / "metrics.json").read_text())["final"]["loss"] == loss


def test_a_tokenizer_written_but_not_recorded_is_recorded_on_resume(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = tmp_path / "run"
    assert cli("tokenize", "--data", tiny_data, "--run", run, "--config", tiny_config).code == 0
    manifest = json.loads((run / "manifest.json").read_text())
    # A kill between writing tokenizer/ and recording its hash in the run's manifest.
    (run / "manifest.json").unlink()
    _train(cli, "--stage", "all", "--run", run, "--resume")
    assert (
        json.loads((run / "manifest.json").read_text())["tokenizer_hash"]
        == (manifest["tokenizer_hash"])
    )


def test_a_resumed_tokenizer_draws_the_codebook_reseeds_it_would_have(
    cli, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Many codes for little data: dead codes are re-seeded, from the tokenizer's own
    # generator, after the interruption too.
    data = make_store(tmp_path / "d.zarr", episodes=12)
    config = tmp_path / "c.yaml"
    config.write_text(
        TINY_CONFIG.replace("steps: 30", "steps: 60").replace(
            "codebook_size: 4", "codebook_size: 16"
        )
    )
    args = ("--data", data, "--config", config)
    assert cli("tokenize", *args, "--run", tmp_path / "whole").code == 0
    interrupt_after_checkpoint(monkeypatch, 15)
    assert cli("tokenize", *args, "--run", tmp_path / "parts").code == 130
    assert cli("tokenize", "--run", tmp_path / "parts", "--resume").code == 0
    whole = load_tensors(tmp_path / "whole" / "tokenizer" / "weights.safetensors")
    parts = load_tensors(tmp_path / "parts" / "tokenizer" / "weights.safetensors")
    assert all(torch.equal(value, parts[key]) for key, value in whole.items())


def test_a_fresh_run_drops_an_earlier_trainings_checkpoints(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = tmp_path / "run"
    assert cli("tokenize", "--data", tiny_data, "--run", run, "--config", tiny_config).code == 0
    _train(cli, "--stage", "gpt", "--run", run, "--steps", "40")
    _train(cli, "--stage", "gpt", "--run", run, "--force", "--steps", "20")
    kept = sorted(p.name for p in (run / "policy" / "checkpoints").iterdir())
    assert kept == ["step_0000010", "step_0000020"]


# ----- a real SIGKILL -----------------------------------------------------------------------
def _vqbet(*args: object) -> list[str]:
    return [sys.executable, "-m", "vqbet_cli", *map(str, args)]


@pytest.mark.slow  # about 14 s; tests/test_signals.py covers SIGTERM in the default run
def test_sigkill_and_resume_through_the_command_line_gives_the_same_weights(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    config = tmp_path / "kill.yaml"  # checkpoints every 20 of 200 steps: killed mid-run
    config.write_text(
        tiny_config.read_text()
        .replace("steps: 20", "steps: 200")
        .replace("checkpoint_every: 10", "checkpoint_every: 20")
        .replace("log_every: 5", "log_every: 10")
    )
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert cli("tokenize", "--data", tiny_data, "--run", whole, "--config", config).code == 0
    shutil.copytree(whole, parts)  # the same tokenizer: only the policy stage is killed
    train = ("train", "--stage", "gpt", "--device", "cpu", "--threads", "1", "--run")
    subprocess.run(_vqbet(*train, whole), cwd=REPO, check=True, capture_output=True)
    killed = subprocess.Popen(
        _vqbet(*train, parts, "--resume"),
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    checkpoints = parts / "policy" / "checkpoints"
    deadline = time.monotonic() + 120
    while latest_checkpoint(checkpoints) is None:  # a first checkpoint: killed mid-training
        assert killed.poll() is None, killed.stderr.read() if killed.stderr else ""
        assert time.monotonic() < deadline
        time.sleep(0.002)
    killed.send_signal(signal.SIGKILL)
    assert killed.wait(timeout=30) == -signal.SIGKILL
    assert not (parts / "policy" / "manifest.json").exists()
    stopped_at = latest_checkpoint(checkpoints)
    assert stopped_at is not None and stopped_at.name < "step_0000200"
    resumed = subprocess.run(
        _vqbet(*train, parts, "--resume"), cwd=REPO, capture_output=True, text=True
    )
    assert resumed.returncode == 0, resumed.stderr
    assert (parts / "policy" / "weights.safetensors").read_bytes() == (
        whole / "policy" / "weights.safetensors"
    ).read_bytes()
    _assert_same_weights(whole, parts)
