from __future__ import annotations

from pathlib import Path

import pytest

from vqbet_cli.artifacts import atomic_directory, atomic_write_text, ensure_writable_target
from vqbet_cli.errors import OutputExistsError, UsageError


def test_atomic_write_replaces_whole_files_and_leaves_no_temporaries(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "metrics.json"
    atomic_write_text(target, "{}")
    atomic_write_text(target, '{"a": 1}')
    assert target.read_text() == '{"a": 1}'
    assert [p.name for p in target.parent.iterdir()] == ["metrics.json"]


def test_interrupted_directory_write_leaves_the_old_content(tmp_path: Path) -> None:
    target = tmp_path / "store.zarr"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt), atomic_directory(target, force=True) as tmp:
        (tmp / "new.txt").write_text("half")
        raise KeyboardInterrupt
    assert [p.name for p in tmp_path.iterdir()] == ["store.zarr"]
    assert [p.name for p in target.iterdir()] == ["old.txt"]


def test_completed_directory_write_replaces_only_with_force(tmp_path: Path) -> None:
    target = tmp_path / "store.zarr"
    with atomic_directory(target) as tmp:
        (tmp / "a.txt").write_text("a")
    with pytest.raises(OutputExistsError), atomic_directory(target):
        pass
    with atomic_directory(target, force=True) as tmp:
        (tmp / "b.txt").write_text("b")
    assert [p.name for p in target.iterdir()] == ["b.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["store.zarr"]


def test_existing_output_needs_force(tmp_path: Path) -> None:
    (tmp_path / "x").write_text("")
    with pytest.raises(OutputExistsError, match="--force"):
        ensure_writable_target(tmp_path / "x", force=False)
    ensure_writable_target(tmp_path / "x", force=True)


def test_an_output_where_nothing_can_be_written_is_refused_first(tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("kept")
    with pytest.raises(UsageError, match=r"cannot write in .*a-file \(Not a directory\)"):
        ensure_writable_target(tmp_path / "a-file" / "new" / "store.zarr", force=False)
    ensure_writable_target(tmp_path / "new" / "deeper" / "store.zarr", force=False)
    assert not (tmp_path / "new").exists()  # the check creates nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_atomic_writes_get_the_usual_file_mode(tmp_path) -> None:
    import os

    from vqbet_cli.artifacts import atomic_write_text, default_file_mode

    path = tmp_path / "x.json"
    atomic_write_text(path, "{}")
    assert os.stat(path).st_mode & 0o777 == default_file_mode()
