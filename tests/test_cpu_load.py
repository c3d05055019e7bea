"""The cores this process may use, and the tasks running on them besides it."""

from __future__ import annotations

from pathlib import Path

from vqbet_cli import cpu_load


def test_other_tasks_are_counted_without_the_reader(run_queue) -> None:
    run_queue(3)
    assert cpu_load.tasks_running_elsewhere() == 2
    assert cpu_load.busy_cores() == (2, 2)
    run_queue(2)
    assert cpu_load.tasks_running_elsewhere() == 1
    assert cpu_load.busy_cores() is None


def test_an_unreadable_run_queue_is_not_called_busy(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(cpu_load, "LOADAVG", tmp_path / "missing")
    assert cpu_load.tasks_running_elsewhere() is None and cpu_load.busy_cores() is None
    (tmp_path / "missing").write_text("garbage\n")
    assert cpu_load.tasks_running_elsewhere() is None


def test_usable_cores_is_at_least_one() -> None:
    assert cpu_load.usable_cores() >= 1
