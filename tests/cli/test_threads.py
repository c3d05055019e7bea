"""Thread counts for torch, and the note where other work already takes every core."""

from __future__ import annotations

import pytest
import torch

from vqbet_cli.cli import threads
from vqbet_cli.errors import UsageError


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_busy_cores_and_default_threads_give_a_note(run_queue, restore_threads, capsys) -> None:
    torch.set_num_threads(2)
    run_queue(3)
    threads.use_threads(None)
    note = capsys.readouterr().err
    assert note.count("\n") == 1
    assert "other work keeps every core busy (2 tasks running, 2 cores)" in note
    assert "--threads 1" in note
    assert torch.get_num_threads() == 2  # the note advises; it does not choose


def test_quiet_cores_or_a_given_count_give_no_note(run_queue, restore_threads, capsys) -> None:
    torch.set_num_threads(2)
    run_queue(1)
    threads.use_threads(None)
    run_queue(5)
    threads.use_threads(1)
    assert capsys.readouterr().err == ""
    assert torch.get_num_threads() == 1


def test_zero_threads_are_refused_in_the_option_name(restore_threads) -> None:
    with pytest.raises(UsageError, match="--threads must be >= 1"):
        threads.use_threads(0)


def test_timing_on_busy_cores_says_so(run_queue, capsys) -> None:
    run_queue(4)
    threads.warn_if_busy_for_timing()
    assert "slower and noisier than a quiet machine's" in capsys.readouterr().err
    run_queue(1)
    threads.warn_if_busy_for_timing()
    assert capsys.readouterr().err == ""
