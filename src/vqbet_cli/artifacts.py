"""Atomic writes: nothing is half-written, and nothing existing is replaced without force."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vqbet_cli.errors import OutputExistsError, UsageError


def ensure_writable_target(path: Path, force: bool) -> None:
    """Refuse an existing output unless the user asked to replace it, and an output where
    nothing can be written (permissions, a read-only or virtual file system), before any
    work is done for it."""
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path} already exists; pass --force to replace it")
    ancestor = path.absolute().parent
    while not ancestor.exists():  # the folders a write would create
        ancestor = ancestor.parent
    try:
        # A real write, not os.access: root passes access checks on read-only mounts too.
        with tempfile.TemporaryFile(dir=ancestor):
            pass
    except OSError as exc:
        raise UsageError(f"{path}: cannot write in {ancestor} ({exc.strerror})") from None


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a file through a temporary sibling and a rename, so readers never see half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); a written artefact gets the usual mode.
        os.fchmod(fd, default_file_mode())
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def default_file_mode() -> int:
    """The mode a newly created file gets here (0666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def atomic_directory(path: Path, force: bool = False) -> Iterator[Path]:
    """Yield a temporary directory beside `path`; on success it becomes `path`.

    On any error (Ctrl-C included) the temporary directory is removed and whatever was
    at `path` before is left untouched. With `force`, an existing `path` is replaced
    only after the new content is complete.
    """
    path = Path(path)
    ensure_writable_target(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_path(tmp, path)


def replace_path(new: Path, target: Path) -> None:
    """Move `new` to `target`, replacing a previous `target` only once `new` is in place."""
    if not target.exists():
        os.replace(new, target)
        return
    backup = target.with_name(f".{target.name}.old-{os.getpid()}")
    os.replace(target, backup)
    try:
        os.replace(new, target)
    except BaseException:
        os.replace(backup, target)
        raise
    if backup.is_dir():
        shutil.rmtree(backup, ignore_errors=True)
    else:
        backup.unlink(missing_ok=True)


# ----- manifests and hashes -----------------------------------------------------------------
MANIFEST = "manifest.json"
MANIFEST_SCHEMA = 1


def sha256_file(path: Path) -> str:
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def content_hash(files: dict[str, str]) -> str:
    """One hash for a set of files: sha256 over their sorted names and hashes."""
    import hashlib

    text = "\n".join(f"{name} {digest}" for name, digest in sorted(files.items()))
    return hashlib.sha256(text.encode()).hexdigest()


def write_manifest(folder: Path, kind: str, extra: dict | None = None) -> dict:
    """Hash every file in `folder` (not sub-folders) and write its manifest atomically."""
    import json
    import time

    from vqbet_cli import __version__

    folder = Path(folder)
    files = {
        p.name: sha256_file(p)
        for p in sorted(folder.iterdir())
        if p.is_file() and p.name != MANIFEST and not p.name.startswith(".")
    }
    manifest = {
        "schema_version": MANIFEST_SCHEMA,
        "kind": kind,
        "package_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "files": files,
        "content_hash": content_hash(files),
        **(extra or {}),
    }
    atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return manifest


def read_manifest(folder: Path, kind: str | None = None, verify: bool = True) -> dict:
    """Read a manifest and check every file it names against its hash."""

    from vqbet_cli.errors import ArtifactError

    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise ArtifactError(f"{folder}: no {MANIFEST} (not an artefact folder)")
    manifest = read_json(path, "corrupt manifest")
    if kind is not None and manifest.get("kind") != kind:
        raise ArtifactError(f"{folder}: holds a {manifest.get('kind')!r}, expected a {kind!r}")
    if manifest.get("schema_version", 0) > MANIFEST_SCHEMA:
        raise ArtifactError(
            f"{folder}: made by a newer vqbet (schema {manifest['schema_version']})"
        )
    if verify:
        for name, digest in manifest.get("files", {}).items():
            file = folder / name
            if not file.is_file():
                raise ArtifactError(f"{folder}: {name} is missing")
            if sha256_file(file) != digest:
                raise ArtifactError(
                    f"{file}: corrupt or modified (its sha256 does not match the manifest)"
                )
    return manifest


def read_json(path: Path, problem: str) -> Any:
    """A JSON file's content; an unreadable one is an ArtifactError saying `problem`."""
    import json

    from vqbet_cli.errors import ArtifactError

    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{path}: {problem} ({exc})") from exc


def save_tensors(path: Path, tensors: dict) -> None:
    """safetensors file written atomically (contiguous CPU copies of the tensors)."""
    from safetensors.torch import save

    data = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    atomic_write_bytes(Path(path), save(data))


def load_tensors(path: Path) -> dict:
    from safetensors.torch import load

    from vqbet_cli.errors import ArtifactError

    try:
        return load(Path(path).read_bytes())
    except FileNotFoundError as exc:
        raise ArtifactError(f"{path}: missing") from exc
    except Exception as exc:  # safetensors raises its own error type for damaged files
        raise ArtifactError(f"{path}: not a readable safetensors file ({exc})") from exc
