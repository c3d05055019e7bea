from __future__ import annotations

from pathlib import Path

import pytest

from vqbet_cli.artifacts.files import atomic_directory, atomic_write_text, ensure_writable_target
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

    from vqbet_cli.artifacts.files import atomic_write_text, default_file_mode

    path = tmp_path / "x.json"
    atomic_write_text(path, "{}")
    assert os.stat(path).st_mode & 0o777 == default_file_mode()


# ----- an OSError that names no file gets the place it was writing ---------------------------
def _no_space(*_: object) -> None:
    import errno

    raise OSError(errno.ENOSPC, "No space left on device")  # as write(), fsync() raise it


def test_naming_adds_the_place_and_keeps_the_errno(tmp_path: Path) -> None:
    import errno

    from vqbet_cli.artifacts.files import naming

    with pytest.raises(OSError) as caught, naming(tmp_path / "out.json"):
        _no_space()
    assert caught.value.errno == errno.ENOSPC
    assert caught.value.strerror == "No space left on device"
    assert caught.value.filename == str(tmp_path / "out.json")
    # A name of its own is kept; one inside the temporary is where it will be.
    with pytest.raises(PermissionError) as caught, naming(tmp_path / "out"):
        raise PermissionError(errno.EACCES, "Permission denied", "/etc/shadow")
    assert caught.value.filename == "/etc/shadow"
    tmp = tmp_path / ".out.abc.partial"
    with pytest.raises(OSError) as caught, naming(tmp_path / "out", temporary=tmp):
        raise OSError(errno.EIO, "Input/output error", str(tmp / "data" / "0.0"))
    assert caught.value.filename == str(tmp_path / "out" / "data" / "0.0")


def test_a_full_disk_names_the_file_being_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno
    import os

    import vqbet_cli.artifacts.files as artifacts

    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full on this system")

    def open_dev_full(fd: int, mode: str) -> object:
        os.close(fd)
        return open("/dev/full", mode)  # the kernel's own ENOSPC, on flush

    monkeypatch.setattr(artifacts.os, "fdopen", open_dev_full)
    target = tmp_path / "metrics.json"
    with pytest.raises(OSError) as caught:
        atomic_write_text(target, "{}")
    assert (caught.value.errno, caught.value.filename) == (errno.ENOSPC, str(target))
    assert list(tmp_path.iterdir()) == []  # no temporary left behind


@pytest.mark.parametrize("write", ["text", "manifest", "tensors"])
def test_every_atomic_writer_names_its_file_when_fsync_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, write: str
) -> None:
    import vqbet_cli.artifacts.files as artifacts

    (tmp_path / "weights.bin").write_bytes(b"w")
    monkeypatch.setattr(artifacts.os, "fsync", _no_space)
    with pytest.raises(OSError) as caught:
        if write == "text":
            atomic_write_text(tmp_path / "a.json", "{}")
        elif write == "manifest":
            artifacts.write_manifest(tmp_path, "policy")
        else:
            import torch

            artifacts.save_tensors(tmp_path / "w.safetensors", {"w": torch.zeros(2)})
    named = {"text": "a.json", "manifest": "manifest.json", "tensors": "w.safetensors"}[write]
    assert caught.value.filename == str(tmp_path / named)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["weights.bin"]


def test_a_directory_write_names_the_output_not_its_temporary(tmp_path: Path) -> None:
    import errno

    target = tmp_path / "store.zarr"
    with pytest.raises(OSError) as caught, atomic_directory(target):
        _no_space()
    assert caught.value.filename == str(target)
    with pytest.raises(OSError) as caught, atomic_directory(target) as tmp:
        raise OSError(errno.EIO, "Input/output error", str(tmp / "data" / "0.0"))
    assert caught.value.filename == str(target / "data" / "0.0")
    # A nameless error a read can raise too may be of another file the body reads: unnamed.
    with pytest.raises(OSError) as caught, atomic_directory(target):
        raise OSError(errno.EIO, "Input/output error")
    assert caught.value.filename is None
    assert list(tmp_path.iterdir()) == []


def test_a_refused_rename_names_the_target(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    import vqbet_cli.artifacts.files as artifacts

    new = tmp_path / ".store.zarr.abc.partial"
    new.mkdir()

    def refuse(src: object, dst: object) -> None:
        raise OSError(errno.EROFS, "Read-only file system", str(src), str(dst))

    monkeypatch.setattr(artifacts.os, "replace", refuse)
    with pytest.raises(OSError) as caught:
        artifacts.replace_path(new, tmp_path / "store.zarr")
    assert caught.value.filename == str(tmp_path / "store.zarr")


def test_a_refused_read_of_tensors_is_the_systems_not_a_corrupt_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vqbet_cli.artifacts.files import load_tensors

    path = tmp_path / "w.safetensors"
    path.write_bytes(b"x")

    def refuse(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", refuse)
    with pytest.raises(PermissionError) as caught:
        load_tensors(path)
    assert caught.value.filename == str(path)


# ----- manifest_problems ------------------------------------------------------------------
def test_manifest_problems_lists_every_difference(tmp_path: Path) -> None:
    from vqbet_cli.artifacts.files import manifest_problems, write_manifest

    for name in ("a.bin", "b.bin", "c.bin"):
        (tmp_path / name).write_bytes(name.encode())
    write_manifest(tmp_path, "policy")
    assert manifest_problems(tmp_path, "policy")[1] == []
    (tmp_path / "a.bin").write_bytes(b"changed")
    (tmp_path / "b.bin").unlink()
    (tmp_path / "README.md").write_text("added")
    (tmp_path / ".hidden").write_text("ignored, as write_manifest ignores it")
    manifest, problems = manifest_problems(tmp_path, "tokenizer")
    assert manifest is not None and manifest["kind"] == "policy"
    assert problems == [
        "holds a 'policy', expected a 'tokenizer'",
        "a.bin is corrupt or modified (its sha256 does not match the manifest)",
        "b.bin is missing",
        "README.md is not in the manifest",
    ]


def test_manifest_problems_of_a_folder_without_a_readable_manifest(tmp_path: Path) -> None:
    from vqbet_cli.artifacts.files import manifest_problems

    assert manifest_problems(tmp_path) == (None, ["no manifest.json"])
    (tmp_path / "manifest.json").write_text("{not json")
    assert manifest_problems(tmp_path) == (None, ["manifest.json is not valid JSON"])


def test_manifest_problems_sees_a_manifest_edited_to_fit_a_changed_file(tmp_path: Path) -> None:
    import json

    from vqbet_cli.artifacts.files import manifest_problems, sha256_file, write_manifest

    (tmp_path / "a.bin").write_bytes(b"a")
    write_manifest(tmp_path, "policy")
    (tmp_path / "a.bin").write_bytes(b"changed")
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["files"]["a.bin"] = sha256_file(tmp_path / "a.bin")
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert manifest_problems(tmp_path)[1] == [
        "the manifest's content_hash is not that of the files it lists"
    ]
