"""Atomic writes: nothing is half-written, and nothing existing is replaced without force."""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from vqbet_cli.errors import OutputExistsError, UsageError

# Refusals that only a write can meet: a body that also reads other files may raise them
# for nothing but the output it writes.
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS})


@contextlib.contextmanager
def naming(
    path: Path | str, temporary: Path | str | None = None, writes_only: bool = False
) -> Iterator[None]:
    """Name `path` in an OSError that names no file, and re-raise it.

    A write, flush or fsync refused by a full disk says only "No space left on device";
    the errno and strerror are kept (the command line still exits 74), the place is added.
    A name inside `temporary`, the hidden sibling written in place of `path`, becomes the
    same name inside `path`: the user knows their output, not its temporary. With
    `writes_only`, a nameless error is named only if its errno is one only a write meets.
    """
    try:
        yield
    except OSError as exc:
        refusal = copy_refusal(exc) or exc
        if refusal.errno is None:  # a library's own error (a codec's), not the system's
            raise
        nameless = refusal.filename is None
        refusal.filename = _moved_out_of(temporary, refusal.filename, Path(path))
        refusal.filename2 = _moved_out_of(temporary, refusal.filename2, Path(path))
        if nameless and not (writes_only and refusal.errno not in WRITE_ERRNOS):
            refusal.filename = str(path)
        if refusal is exc:
            raise
        raise refusal from exc


def copy_refusal(exc: OSError) -> OSError | None:
    """The first failure of a `shutil.copytree` as an OSError naming the file it wrote.

    copytree gathers its failures into one shutil.Error, which keeps of each only the
    text: it has no errno and no filename, and its message is a list of tuples.
    """
    if not isinstance(exc, shutil.Error) or not exc.args or not isinstance(exc.args[0], list):
        return None
    failures = [f for f in exc.args[0] if isinstance(f, tuple) and len(f) == 3]
    if not failures:
        return None
    _, written, why = failures[0]
    # OSError's text is "[Errno N] strerror: 'name'" (-> 'name2').
    parsed = re.match(r"\[Errno (\d+)\] (.*?)(?:: '.*)?$", str(why))
    if parsed is None:
        return OSError(None, str(why), str(written))
    return OSError(int(parsed[1]), parsed[2], str(written))


def _moved_out_of(temporary: Path | str | None, filename: Any, path: Path) -> Any:
    """`filename`, or where it will be once `temporary` has become `path`."""
    if temporary is None or not isinstance(filename, str | os.PathLike):
        return filename
    try:
        inner = Path(filename).relative_to(temporary)
    except ValueError:  # not inside the temporary: a name of its own
        return filename
    return str(path / inner)


def _make_temporary(path: Path, make: Callable[..., Any], suffix: str) -> Any:
    """A hidden sibling of `path` from mkstemp or mkdtemp; a refusal names `path`, not the
    sibling's random name."""
    try:
        return make(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    except OSError as exc:
        exc.filename = str(path)
        raise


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
    with naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _make_temporary(path, tempfile.mkstemp, ".tmp")
    try:
        with naming(path, temporary=tmp):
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
    with naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(_make_temporary(path, tempfile.mkdtemp, ".partial"))
    try:
        # The body may read other files: only what a write alone meets is put on `path`.
        with naming(path, temporary=tmp, writes_only=True):
            yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_path(tmp, path)


def replace_path(new: Path, target: Path) -> None:
    """Move `new` to `target`, replacing a previous `target` only once `new` is in place."""
    with naming(target, temporary=new):
        _replace_keeping_a_backup(Path(new), Path(target))


def _replace_keeping_a_backup(new: Path, target: Path) -> None:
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
    with naming(path), open(path, "rb") as handle:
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
    files = {name: sha256_file(folder / name) for name in sorted(_hashable_files(folder))}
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
    problems = _header_problems(manifest, kind)
    if verify:
        problems += _file_problems(folder, manifest.get("files", {}))
    if problems:
        raise ArtifactError(f"{folder}: {problems[0]}")
    return manifest


def manifest_problems(folder: Path, kind: str | None = None) -> tuple[dict | None, list[str]]:
    """A folder's manifest (None if unreadable) and every way the folder differs from it.

    Unlike `read_manifest`, which stops at the first problem, this lists them all, and also
    names files the manifest does not list: `write_manifest` lists every file of the folder
    but hidden ones, so an unlisted file was added or replaced after it was written.
    Sub-folders are not part of a manifest.
    """
    from vqbet_cli.errors import ArtifactError

    folder = Path(folder)
    if not (folder / MANIFEST).is_file():
        return None, [f"no {MANIFEST}"]
    try:
        manifest = read_json(folder / MANIFEST, "corrupt manifest")
    except ArtifactError:
        return None, [f"{MANIFEST} is not valid JSON"]
    if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
        return None, [f"{MANIFEST} lists no files"]
    listed: dict[str, str] = manifest["files"]
    problems = _header_problems(manifest, kind)
    if manifest.get("content_hash") != content_hash(listed):
        problems.append("the manifest's content_hash is not that of the files it lists")
    problems += _file_problems(folder, listed)
    problems += [f"{name} is not in the manifest" for name in _hashable_files(folder) - set(listed)]
    return manifest, problems


def _header_problems(manifest: dict, kind: str | None) -> list[str]:
    """What a manifest's own fields say against reading it as a `kind`."""
    problems = []
    if kind is not None and manifest.get("kind") != kind:
        problems.append(f"holds a {manifest.get('kind')!r}, expected a {kind!r}")
    if manifest.get("schema_version", 0) > MANIFEST_SCHEMA:
        problems.append(f"made by a newer vqbet (schema {manifest['schema_version']})")
    return problems


def _file_problems(folder: Path, listed: dict[str, str]) -> list[str]:
    """Every file the manifest lists that is missing or differs from its hash."""
    problems = []
    for name, digest in sorted(listed.items()):
        file = folder / name
        if not file.is_file():
            problems.append(f"{name} is missing")
        elif sha256_file(file) != digest:
            problems.append(
                f"{name} is corrupt or modified (its sha256 does not match the manifest)"
            )
    return problems


def _hashable_files(folder: Path) -> set[str]:
    """The files `write_manifest` hashes: plain files, not hidden, not the manifest."""
    return {
        p.name
        for p in folder.iterdir()
        if p.is_file() and p.name != MANIFEST and not p.name.startswith(".")
    }


def read_json(path: Path, problem: str) -> Any:
    """A JSON file's content; an unreadable one is an ArtifactError saying `problem`."""
    import json

    from vqbet_cli.errors import ArtifactError

    try:
        with naming(path):
            text = Path(path).read_text()
        return json.loads(text)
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

    path = Path(path)
    try:
        with naming(path):
            data = path.read_bytes()
    except FileNotFoundError as exc:
        raise ArtifactError(f"{path}: missing") from exc
    # Any other refusal (permissions, a failing disk) is the system's: exit 74, not 4.
    try:
        return load(data)
    except Exception as exc:  # safetensors raises its own error type for damaged files
        raise ArtifactError(f"{path}: not a readable safetensors file ({exc})") from exc
