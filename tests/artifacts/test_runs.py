"""Run directories: where a run's recorded dataset is found from another folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from vqbet_cli.artifacts.runs import locate_data


def test_locate_data_finds_a_relative_path_above_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "data" / "demos.zarr").mkdir(parents=True)
    run = tmp_path / "runs" / "base"
    run.mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert locate_data("data/demos.zarr", run) == Path("data/demos.zarr")  # as recorded
    monkeypatch.chdir(run)
    assert locate_data("data/demos.zarr", run) == tmp_path / "data" / "demos.zarr"
    assert locate_data("data/other.zarr", run) is None
    assert locate_data(str(tmp_path / "gone.zarr"), run) is None
    assert locate_data(None, run) is None
