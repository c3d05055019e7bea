"""Thread counts for torch, and the note where other work already takes every core."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vqbet_cli import cpu_load
from vqbet_cli.cli import threads
from vqbet_cli.errors import UsageError


@pytest.fixture
def loadavg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Point the reader at a fake /proc/loadavg whose run queue holds `running` tasks."""

    def set_running(running: int, cores: int = 2) -> None:
        fake = tmp_path / "loadavg"
        fake.write_text(f"1.90 2.80 2.70 {running}/127 5262\n")
        monkeypatch.setattr(cpu_load, "LOADAVG", fake)
        monkeypatch.setattr(cpu_load, "usable_cores", lambda: cores)

    return set_running


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_busy_cores_and_default_threads_give_a_note(loadavg, restore_threads, capsys) -> None:
    torch.set_num_threads(2)
    loadavg(3)
    threads.use_threads(None)
    note = capsys.readouterr().err
    assert note.count("\n") == 1
    assert "other work keeps every core busy (2 tasks running, 2 cores)" in note
    assert "--threads 1" in note
    assert torch.get_num_threads() == 2  # the note advises; it does not choose


def test_quiet_cores_or_a_given_count_give_no_note(loadavg, restore_threads, capsys) -> None:
    torch.set_num_threads(2)
    loadavg(1)
    threads.use_threads(None)
    loadavg(5)
    threads.use_threads(1)
    assert capsys.readouterr().err == ""
    assert torch.get_num_threads() == 1


def test_zero_threads_are_refused_in_the_option_name(restore_threads) -> None:
    with pytest.raises(UsageError, match="--threads must be >= 1"):
        threads.use_threads(0)


def test_timing_on_busy_cores_says_so(loadavg, capsys) -> None:
    loadavg(4)
    threads.warn_if_busy_for_timing()
    assert "slower and noisier than a quiet machine's" in capsys.readouterr().err
    loadavg(1)
    threads.warn_if_busy_for_timing()
    assert capsys.readouterr().err == ""
