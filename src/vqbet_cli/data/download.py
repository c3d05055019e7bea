"""Download published datasets: resumable HTTP transfer, hash checks, safe zip extraction.

Only the standard library speaks HTTP here (urllib), so the tool needs no extra dependency.
A download goes to `<dest>.part` and becomes `<dest>` only once complete and verified, so an
interrupted transfer can be resumed and a corrupt one is never mistaken for a good one.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.client
import os
import re
import shutil
import stat
import urllib.error
import urllib.parse
import urllib.request
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from vqbet_cli import __version__
from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
from vqbet_cli.data.sources import RemoteDataset
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.errors import (
    ArtifactError,
    DataError,
    NetworkError,
)

__all__ = [
    "DownloadResult",
    "ProgressCallback",
    "RemoteDataset",
    "download_dataset",
    "download_file",
]

# Called with (bytes on disk so far, expected total or None when the server does not say).
ProgressCallback = Callable[[int, int | None], None]

DOWNLOADS_DIR = ".downloads"
DEFAULT_TIMEOUT = 30.0  # seconds without any data before a transfer is given up
_USER_AGENT = f"vqbet-cli/{__version__}"
# The errors a transfer can fail with once the request has been sent (URLError and
# timeouts are OSErrors; IncompleteRead and friends are HTTPExceptions).
_TRANSFER_ERRORS = (OSError, http.client.HTTPException)
_CONTENT_RANGE = re.compile(r"bytes\s+(\d+)-(\d+)/(\d+|\*)")


@dataclass(frozen=True)
class DownloadResult:
    path: Path  # the extracted store
    archive_sha256: str  # sha256 of the whole archive as received
    content_fingerprint: str  # EpisodeStore.fingerprint() of the extracted store
    bytes_downloaded: int  # bytes received over the network by this call
    resumed: bool  # True when an earlier partial download was continued


# ----- one file over HTTP -------------------------------------------------------------------
@dataclass(frozen=True)
class _Transfer:
    sha256: str
    received: int
    resumed: bool


def _reason(exc: BaseException, timeout: float) -> str:
    """A short human reason for a failed transfer."""
    if isinstance(exc, urllib.error.HTTPError):
        return f"HTTP {exc.code} {exc.reason}".strip()
    if isinstance(exc, urllib.error.URLError):
        inner = exc.reason
        return _reason(inner, timeout) if isinstance(inner, BaseException) else str(inner)
    if isinstance(exc, TimeoutError):
        return f"timed out after {timeout:g} s"
    if isinstance(exc, http.client.IncompleteRead):
        return f"connection closed early ({len(exc.partial)} bytes of a chunk read)"
    if isinstance(exc, http.client.RemoteDisconnected):
        return "the server closed the connection without answering"
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _network_error(url: str, reason: str, part: Path) -> NetworkError:
    kept = part.exists() and part.stat().st_size > 0
    hint = "; run again to resume" if kept else ""
    return NetworkError(f"download of {url} failed: {reason}{hint}")


def _open(url: str, offset: int, timeout: float) -> http.client.HTTPResponse:
    headers = {"User-Agent": _USER_AGENT, "Accept-Encoding": "identity"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    request = urllib.request.Request(url, headers=headers)
    return urllib.request.urlopen(request, timeout=timeout)


def _transfer(
    url: str,
    dest: Path,
    *,
    expected_sha256: str | None,
    progress: ProgressCallback | None,
    timeout: float,
    chunk_size: int,
) -> _Transfer:
    dest = Path(dest)
    part = dest.with_name(dest.name + ".part")
    try:
        scheme = urllib.parse.urlsplit(url).scheme
    except ValueError as exc:
        raise NetworkError(f"download of {url} failed: invalid URL ({exc})") from None
    if scheme not in ("http", "https", "file"):
        raise NetworkError(f"download of {url} failed: unsupported URL scheme '{scheme}'")
    dest.parent.mkdir(parents=True, exist_ok=True)

    # Two tries at most: a resume the server refuses (416, or a range it did not honour
    # properly) falls back once to a download from zero.
    for attempt in range(2):
        offset = part.stat().st_size if part.exists() and attempt == 0 else 0
        try:
            response = _open(url, offset, timeout)
        except urllib.error.HTTPError as exc:
            exc.close()
            if exc.code == 416 and offset:  # the .part is not a prefix we can continue
                part.unlink(missing_ok=True)
                continue
            raise _network_error(url, _reason(exc, timeout), part) from None
        except (*_TRANSFER_ERRORS, ValueError) as exc:
            raise _network_error(url, _reason(exc, timeout), part) from None

        with response:
            status = getattr(response, "status", None) or 200  # file:// has no status
            length_header = response.headers.get("Content-Length")
            length = int(length_header) if length_header and length_header.isdigit() else None
            if status == 206:
                match = _CONTENT_RANGE.fullmatch(response.headers.get("Content-Range", "").strip())
                if not offset or not match or int(match.group(1)) != offset:
                    # A partial answer that does not continue our .part: start again cleanly.
                    part.unlink(missing_ok=True)
                    continue
                resumed = True
            elif status == 200:
                offset, resumed = 0, False  # the server ignored Range: restart from zero
            else:
                raise _network_error(url, f"unexpected HTTP status {status}", part)
            total = offset + length if length is not None else None

            digest = hashlib.sha256()
            if resumed:  # the hash covers the whole file, the bytes already on disk first
                with part.open("rb") as existing:
                    while block := existing.read(chunk_size):
                        digest.update(block)
            done, received = offset, 0
            with part.open("ab" if resumed else "wb") as handle:
                if progress is not None:
                    progress(done, total)
                while True:
                    try:
                        block = response.read(chunk_size)
                    except _TRANSFER_ERRORS as exc:
                        raise _network_error(url, _reason(exc, timeout), part) from None
                    if not block:
                        break
                    handle.write(block)
                    digest.update(block)
                    done += len(block)
                    received += len(block)
                    if progress is not None:
                        progress(done, total)
                handle.flush()
                os.fsync(handle.fileno())
            # urllib does not complain when the connection closes early: check it ourselves.
            if length is not None and received != length:
                raise _network_error(url, f"connection closed after {done} of {total} bytes", part)
        break
    else:  # pragma: no cover - only reached if the server refuses two fresh downloads
        raise _network_error(url, "the server's partial answers do not match the request", part)

    actual = digest.hexdigest()
    if expected_sha256 is not None and actual != expected_sha256.lower():
        part.unlink(missing_ok=True)
        raise ArtifactError(
            f"{url}: sha256 mismatch (expected {expected_sha256.lower()}, got {actual}); "
            "the partial file was deleted"
        )
    os.replace(part, dest)
    return _Transfer(sha256=actual, received=received, resumed=resumed)


def download_file(
    url: str,
    dest: Path,
    *,
    expected_sha256: str | None,
    progress: ProgressCallback | None = None,
    timeout: float = DEFAULT_TIMEOUT,
    chunk_size: int = 1 << 16,
) -> str:
    """Download `url` to `dest` through `dest.part`, resuming a previous `.part`; return sha256.

    A failed transfer raises NetworkError and keeps the `.part` for the next call; a hash
    mismatch deletes it and raises ArtifactError. `dest` appears only when complete.
    """
    return _transfer(
        url,
        dest,
        expected_sha256=expected_sha256,
        progress=progress,
        timeout=timeout,
        chunk_size=chunk_size,
    ).sha256


# ----- zip extraction -----------------------------------------------------------------------
def _safe_parts(name: str) -> tuple[str, ...] | None:
    """The path parts of a zip member, or None when it could escape the target directory."""
    if "\\" in name or "\x00" in name:
        return None
    path = PurePosixPath(name)
    if path.is_absolute() or re.match(r"^[A-Za-z]:", name):
        return None
    parts = tuple(p for p in path.parts if p not in ("", "."))
    if any(p == ".." for p in parts):
        return None
    return parts


def _extract_member(archive: Path, member: str, target: Path) -> None:
    """Extract the folder `member` of the zip `archive` into the existing directory `target`."""
    prefix = tuple(PurePosixPath(member.strip("/")).parts)
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise ArtifactError(f"{archive}: not a readable zip archive ({exc})") from None
    with zf:
        infos = zf.infolist()
        # One unsafe name makes the whole archive suspect, even outside the member folder.
        for info in infos:
            if _safe_parts(info.filename) is None:
                raise ArtifactError(
                    f"{archive}: refusing unsafe member path '{info.filename}' "
                    "(absolute or containing '..')"
                )
        selected = []
        for info in infos:
            parts = _safe_parts(info.filename) or ()
            if parts[: len(prefix)] == prefix and len(parts) > len(prefix):
                selected.append((info, parts[len(prefix) :]))
        if not selected:
            tops = sorted({(_safe_parts(i.filename) or ("?",))[0] for i in infos})[:5]
            raise ArtifactError(
                f"{archive}: no '{member}' in the archive (top-level entries: "
                f"{', '.join(tops) or 'none'})"
            )
        for info, rel in selected:
            if stat.S_ISLNK(info.external_attr >> 16):
                raise ArtifactError(f"{archive}: refusing symbolic link '{info.filename}'")
            out = target.joinpath(*rel)
            if info.is_dir():
                out.mkdir(parents=True, exist_ok=True)
                continue
            out.parent.mkdir(parents=True, exist_ok=True)
            try:
                with zf.open(info) as src, out.open("wb") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
            except (zipfile.BadZipFile, EOFError, zlib.error, NotImplementedError) as exc:
                raise ArtifactError(
                    f"{archive}: corrupt member '{info.filename}' ({exc})"
                ) from None


def _archive_name(url: str, dataset: str) -> str:
    try:
        name = PurePosixPath(urllib.parse.unquote(urllib.parse.urlsplit(url).path)).name
    except ValueError:  # a malformed URL: the download itself reports it
        name = ""
    return name if name and name not in (".", "..") else f"{dataset}.zip"


# ----- a dataset ----------------------------------------------------------------------------
def download_dataset(
    dataset: RemoteDataset,
    out_dir: Path,
    *,
    url: str | None = None,
    sha256: str | None = None,
    force: bool = False,
    progress: ProgressCallback | None = None,
) -> DownloadResult:
    """Download `dataset` and extract its store to `out_dir/<member basename>`.

    `url` points at a mirror or a test server; the pinned content fingerprint is checked only
    for the official URL, since another URL may serve other content. `sha256` overrides the
    pinned archive hash. An existing output is replaced only with `force`, and only once the
    new store is complete and verified.
    """
    out_dir = Path(out_dir)
    final = out_dir / PurePosixPath(dataset.member.strip("/")).name
    # Refuse before spending a download on an output we would not be allowed to write.
    ensure_writable_target(final, force)

    source = url or dataset.url
    expected = sha256 or dataset.archive_sha256
    archive = out_dir / DOWNLOADS_DIR / _archive_name(source, dataset.name)
    # Folders this call creates; a failure leaves none of them behind empty.
    created = [p for p in (out_dir, *out_dir.parents) if not p.exists()]
    try:
        transfer = _transfer(
            source,
            archive,
            expected_sha256=expected,
            progress=progress,
            timeout=DEFAULT_TIMEOUT,
            chunk_size=1 << 16,
        )
    except (NetworkError, ArtifactError):
        _remove_empty(archive.parent)  # only if no .part was kept for a resume
        for folder in created:  # innermost first
            _remove_empty(folder)
        raise

    try:
        with atomic_directory(final, force=force) as tmp:
            _extract_member(archive, dataset.member, tmp)
            try:
                fingerprint = EpisodeStore.open(tmp).fingerprint()
            except DataError as exc:
                raise ArtifactError(
                    f"{source}: '{dataset.member}' is not a valid episode store ({exc})"
                ) from None
            pinned = dataset.content_fingerprint
            if pinned is not None and url is None and fingerprint != pinned:
                raise ArtifactError(
                    f"{source}: content fingerprint mismatch for '{dataset.member}' "
                    f"(expected {pinned}, got {fingerprint})"
                )
    except ArtifactError:
        # The archive itself is bad: a later run must fetch it again, so do not keep it.
        archive.unlink(missing_ok=True)
        _remove_empty(archive.parent)
        raise

    archive.unlink(missing_ok=True)
    _remove_empty(archive.parent)
    return DownloadResult(
        path=final,
        archive_sha256=transfer.sha256,
        content_fingerprint=fingerprint,
        bytes_downloaded=transfer.received,
        resumed=transfer.resumed,
    )


def _remove_empty(folder: Path) -> None:
    with contextlib.suppress(OSError):
        folder.rmdir()
