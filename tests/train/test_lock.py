"""One training at a time in a run: the lock on `run/.lock`, between real processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vqbet_cli.artifacts.runs import LOCK_FILE, discard_empty_run
from vqbet_cli.errors import UsageError
from vqbet_cli.train.lock import lock_holder, run_lock

REPO = Path(__file__).resolve().parents[2]

HOLD = """\
import sys, time
from pathlib import Path
from vqbet_cli.train.lock import run_lock
with run_lock(Path(sys.argv[1])):
    print("locked", flush=True)
    time.sleep(120)
"""


def _hold_lock(run: Path) -> subprocess.Popen:
    """Another process holding `run`'s lock, once this returns."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(run)], stdout=subprocess.PIPE, text=True, cwd=REPO
    )
    assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
    return holder


def _kill(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)


def _snapshot(run: Path) -> dict[str, tuple[int, bytes]]:
    """Every file under `run` with its modification time and content."""
    return {
        str(p.relative_to(run)): (p.stat().st_mtime_ns, p.read_bytes())
        for p in sorted(run.rglob("*"))
        if p.is_file()
    }


def _one_line_error(result, code: int) -> None:
    assert result.code == code, result.stderr
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1


def test_a_second_training_is_refused_at_once_and_changes_nothing(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    run = tmp_path / "run"
    assert cli("tokenize", "--data", tiny_data, "--run", run, "--config", tiny_config).code == 0
    holder = _hold_lock(run)
    try:
        before = _snapshot(run)
        began = time.perf_counter()
        for args in (
            ("train", "--stage", "gpt", "--run", run, "--resume"),
            ("train", "--stage", "all", "--run", run, "--data", tiny_data, "--force"),
            ("tokenize", "--run", run, "--data", tiny_data, "--force"),
        ):
            result = cli(*args)
            _one_line_error(result, UsageError.exit_code)
            assert f"{run}: another training (pid {holder.pid}) is using this run" in (
                result.stderr
            )
        assert time.perf_counter() - began < 30  # refused, not waiting for the lock
        assert _snapshot(run) == before
    finally:
        _kill(holder)
    # The system released the killed holder's lock: no stale lock to remove by hand.
    result = cli("train", "--stage", "gpt", "--run", run, "--device", "cpu")
    assert result.code == 0, result.stderr
    assert lock_holder(run) == os.getpid()


def test_a_running_training_holds_its_run_against_another(
    cli, tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    long = tmp_path / "long.yaml"  # long enough to be still training when the second starts
    long.write_text(tiny_config.read_text().replace("steps: 20", "steps: 100000"))
    run = tmp_path / "run"
    assert cli("tokenize", "--data", tiny_data, "--run", run, "--config", long).code == 0
    command = [sys.executable, "-m", "vqbet_cli", "train", "--stage", "gpt", "--run", str(run)]
    training = subprocess.Popen(
        [*command, "--device", "cpu", "--threads", "1"],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while not (run / "policy" / "log.jsonl").exists():  # past the lock: training
            assert training.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        result = cli("train", "--stage", "gpt", "--run", run, "--resume")
        _one_line_error(result, UsageError.exit_code)
        assert f"(pid {training.pid})" in result.stderr
        assert training.poll() is None  # the first training goes on
    finally:
        _kill(training)


def test_one_process_cannot_take_a_run_twice(tmp_path: Path) -> None:
    run = tmp_path / "run"
    pid = rf"\(pid {os.getpid()}\)"
    with run_lock(run), pytest.raises(UsageError, match=pid), run_lock(run):
        pass
    with run_lock(run):  # released on leaving the block
        pass


def test_a_run_made_and_failed_is_discarded_with_its_lock(tmp_path: Path) -> None:
    run = tmp_path / "run"
    with run_lock(run):
        (run / "config.yaml").write_text("data: x\n")
        discard_empty_run(run)
    assert not run.exists()
    kept = tmp_path / "kept"
    with run_lock(kept):
        (kept / "config.yaml").write_text("data: x\n")
        (kept / "manifest.json").write_text("{}")
        discard_empty_run(kept)
    assert sorted(p.name for p in kept.iterdir()) == [LOCK_FILE, "config.yaml", "manifest.json"]
