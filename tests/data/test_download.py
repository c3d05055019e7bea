"""The dataset downloader, against a real HTTP server on 127.0.0.1 serving a zip made here."""

from __future__ import annotations

import hashlib
import io
import re
import socket
import struct
import threading
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.download import download_dataset, download_file
from vqbet_cli.data.sources import RemoteDataset
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.registry import dataset_source
from vqbet_cli.errors import ArtifactError, NetworkError, OutputExistsError, UnknownNameError

MEMBER = "pusht/pusht_cchi_v7_replay.zarr"
STORE_NAME = "pusht_cchi_v7_replay.zarr"


# ----- a small archive ----------------------------------------------------------------------
@dataclass(frozen=True)
class Archive:
    data: bytes
    sha256: str
    fingerprint: str
    n_episodes: int


def _zip_dir(store: Path, prefix: str, extra: dict[str, bytes] | None = None) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("pusht/README.txt", "not part of the store")
        for path in sorted(store.rglob("*")):
            rel = path.relative_to(store).as_posix()
            if path.is_dir():
                zf.writestr(f"{prefix}/{rel}/", b"")
            else:
                zf.write(path, f"{prefix}/{rel}")
        for name, content in (extra or {}).items():
            zf.writestr(name, content)
    return buffer.getvalue()


@pytest.fixture(scope="module")
def source_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("src") / STORE_NAME
    store = EpisodeStore.create(path, env="pusht", fps=10, obs_keys=["obs"], action_keys=["action"])
    rng = np.random.default_rng(0)
    with store:
        for length in (7, 5, 9):
            store.append_episode(
                {
                    "obs": rng.normal(size=(length, 5)).astype(np.float32),
                    "action": rng.normal(size=(length, 2)).astype(np.float32),
                }
            )
    return path


@pytest.fixture(scope="module")
def archive(source_store: Path) -> Archive:
    # Random padding makes the zip large enough to be cut mid-transfer at several places.
    data = _zip_dir(source_store, MEMBER, {"pusht/padding.bin": np.random.bytes(200_000)})
    return Archive(
        data=data,
        sha256=hashlib.sha256(data).hexdigest(),
        fingerprint=EpisodeStore.open(source_store).fingerprint(),
        n_episodes=3,
    )


# ----- a local HTTP server ------------------------------------------------------------------
@dataclass
class ServerState:
    payload: bytes = b""
    support_range: bool = True
    drop_after: int | None = None  # send this many body bytes, then close (once)
    reset: bool = False  # with drop_after: abort with a TCP reset instead of a clean close
    stall: threading.Event | None = None  # wait on this before sending anything
    status: int = 200
    ranges: list[str | None] = field(default_factory=list)  # Range header of each request


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: object) -> None:  # keep pytest output quiet
        pass

    def do_GET(self) -> None:
        state: ServerState = self.server.state  # type: ignore[attr-defined]
        state.ranges.append(self.headers.get("Range"))
        if state.stall is not None:
            state.stall.wait(5)
            return
        if state.status != 200:
            self.send_error(state.status)
            return
        data, start = state.payload, 0
        match = re.fullmatch(r"bytes=(\d+)-", self.headers.get("Range") or "")
        if match and state.support_range:
            start = int(match.group(1))
            if start >= len(data):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        else:
            self.send_response(200)
        body = data[start:]
        self.send_header("Content-Type", "application/zip")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if state.drop_after is not None:
            cut, state.drop_after = state.drop_after, None
            self.wfile.write(body[:cut])
            self.wfile.flush()
            if state.reset:
                self.connection.setsockopt(
                    socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0)
                )
            self.close_connection = True
            return
        self.wfile.write(body)


@dataclass
class Server:
    state: ServerState
    url: str


@pytest.fixture
def server(archive: Archive) -> Iterator[Server]:
    state = ServerState(payload=archive.data)
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    httpd.state = state  # type: ignore[attr-defined]
    # A short poll interval keeps shutdown (once per test) quick.
    thread = threading.Thread(target=httpd.serve_forever, args=(0.01,), daemon=True)
    thread.start()
    try:
        yield Server(state, f"http://127.0.0.1:{httpd.server_address[1]}/data/pusht.zip")
    finally:
        if state.stall is not None:
            state.stall.set()
        httpd.shutdown()
        httpd.server_close()
        thread.join(5)


def _closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir()) if out.exists() else []


# ----- the registry -------------------------------------------------------------------------
def test_pusht_registry_entry() -> None:
    entry = dataset_source("pusht")
    assert entry.url == "https://diffusion-policy.cs.columbia.edu/data/training/pusht.zip"
    assert entry.member == MEMBER
    assert entry.licence == "MIT (Columbia AI & Robotics Lab)"
    assert entry.content_fingerprint is not None
    assert re.fullmatch(r"[0-9a-f]{64}", entry.content_fingerprint)
    assert entry.archive_sha256 is None or re.fullmatch(r"[0-9a-f]{64}", entry.archive_sha256)


def test_unknown_dataset_name() -> None:
    with pytest.raises(UnknownNameError, match=r"unknown dataset 'nope' \(known: .*pusht"):
        dataset_source("nope")


# ----- download_dataset ---------------------------------------------------------------------
def test_full_download(tmp_path: Path, server: Server, archive: Archive) -> None:
    calls: list[tuple[int, int | None]] = []
    result = download_dataset(
        dataset_source("pusht"),
        tmp_path / "out",
        url=server.url,
        sha256=archive.sha256,
        progress=lambda done, total: calls.append((done, total)),
    )
    assert result.path == tmp_path / "out" / STORE_NAME
    assert result.archive_sha256 == archive.sha256
    assert result.content_fingerprint == archive.fingerprint
    assert result.bytes_downloaded == len(archive.data)
    assert result.resumed is False
    store = EpisodeStore.open(result.path)
    assert store.n_episodes == archive.n_episodes
    assert store.fingerprint() == archive.fingerprint
    # Only the store is left: no archive, no .downloads, no temporary directory.
    assert _leftovers(tmp_path / "out") == [STORE_NAME]
    assert not (result.path / "README.txt").exists()
    assert calls[-1] == (len(archive.data), len(archive.data))
    assert server.state.ranges == [None]


def test_download_without_pinned_hash(tmp_path: Path, server: Server, archive: Archive) -> None:
    result = download_dataset(dataset_source("pusht"), tmp_path, url=server.url)
    assert result.archive_sha256 == archive.sha256


def test_wrong_sha256(tmp_path: Path, server: Server) -> None:
    with pytest.raises(ArtifactError, match=r"expected 0{64}, got [0-9a-f]{64}"):
        download_dataset(dataset_source("pusht"), tmp_path, url=server.url, sha256="0" * 64)
    assert not (tmp_path / STORE_NAME).exists()
    assert list((tmp_path / ".downloads").glob("*")) == []


def test_interrupted_download_resumes(tmp_path: Path, server: Server, archive: Archive) -> None:
    cut = 70_000
    server.state.drop_after = cut
    with pytest.raises(NetworkError, match=r"failed: connection closed after 70000 of"):
        download_dataset(dataset_source("pusht"), tmp_path, url=server.url, sha256=archive.sha256)
    part = tmp_path / ".downloads" / "pusht.zip.part"
    assert part.stat().st_size == cut
    assert not (tmp_path / STORE_NAME).exists()

    result = download_dataset(
        dataset_source("pusht"), tmp_path, url=server.url, sha256=archive.sha256
    )
    assert server.state.ranges == [None, f"bytes={cut}-"]
    assert result.resumed is True
    assert result.bytes_downloaded == len(archive.data) - cut
    assert result.archive_sha256 == archive.sha256
    assert EpisodeStore.open(result.path).fingerprint() == archive.fingerprint
    assert not part.exists()


def test_connection_reset_keeps_part(tmp_path: Path, server: Server, archive: Archive) -> None:
    server.state.drop_after, server.state.reset = 50_000, True
    dest = tmp_path / "a.zip"
    with pytest.raises(NetworkError, match=re.escape(server.url)):
        download_file(server.url, dest, expected_sha256=archive.sha256)
    assert not dest.exists()
    assert dest.with_name("a.zip.part").exists()
    assert download_file(server.url, dest, expected_sha256=archive.sha256) == archive.sha256
    assert dest.read_bytes() == archive.data


def test_server_without_range_restarts(tmp_path: Path, server: Server, archive: Archive) -> None:
    server.state.support_range = False
    part = tmp_path / ".downloads" / "pusht.zip.part"
    part.parent.mkdir()
    part.write_bytes(b"stale bytes of some other file")
    result = download_dataset(
        dataset_source("pusht"), tmp_path, url=server.url, sha256=archive.sha256
    )
    assert server.state.ranges == ["bytes=30-"]
    assert result.resumed is False
    assert result.bytes_downloaded == len(archive.data)
    assert result.archive_sha256 == archive.sha256


def test_resume_past_the_end_restarts(tmp_path: Path, server: Server, archive: Archive) -> None:
    dest = tmp_path / "a.zip"
    dest.with_name("a.zip.part").write_bytes(b"x" * (len(archive.data) + 10))
    assert download_file(server.url, dest, expected_sha256=None) == archive.sha256
    assert server.state.ranges == [f"bytes={len(archive.data) + 10}-", None]


def test_existing_output_without_force(tmp_path: Path, server: Server) -> None:
    existing = tmp_path / STORE_NAME
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match="--force"):
        download_dataset(dataset_source("pusht"), tmp_path, url=server.url)
    assert (existing / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in existing.iterdir()) == ["keep.txt"]
    assert server.state.ranges == []  # refused before downloading anything


def test_existing_output_with_force(tmp_path: Path, server: Server, archive: Archive) -> None:
    existing = tmp_path / STORE_NAME
    existing.mkdir()
    (existing / "keep.txt").write_text("old")
    result = download_dataset(dataset_source("pusht"), tmp_path, url=server.url, force=True)
    assert not (existing / "keep.txt").exists()
    assert EpisodeStore.open(result.path).fingerprint() == archive.fingerprint
    assert _leftovers(tmp_path) == [STORE_NAME]


def test_failed_forced_download_keeps_existing(tmp_path: Path, server: Server) -> None:
    existing = tmp_path / STORE_NAME
    existing.mkdir()
    (existing / "keep.txt").write_text("old")
    with pytest.raises(ArtifactError):
        download_dataset(
            dataset_source("pusht"), tmp_path, url=server.url, sha256="f" * 64, force=True
        )
    assert (existing / "keep.txt").read_text() == "old"


def test_unreachable_url(tmp_path: Path) -> None:
    url = f"http://127.0.0.1:{_closed_port()}/pusht.zip"
    with pytest.raises(NetworkError, match=rf"download of {re.escape(url)} failed: connection"):
        download_dataset(dataset_source("pusht"), tmp_path, url=url)
    assert not (tmp_path / STORE_NAME).exists()
    # An output folder the failed download would have created is not left behind empty.
    with pytest.raises(NetworkError):
        download_dataset(dataset_source("pusht"), tmp_path / "new" / "data", url=url)
    assert not (tmp_path / "new").exists()


def test_http_error(tmp_path: Path, server: Server) -> None:
    server.state.status = 404
    with pytest.raises(NetworkError, match="HTTP 404"):
        download_file(server.url, tmp_path / "a.zip", expected_sha256=None)


def test_timeout(tmp_path: Path, server: Server) -> None:
    server.state.stall = threading.Event()
    with pytest.raises(NetworkError, match="timed out"):
        download_file(server.url, tmp_path / "a.zip", expected_sha256=None, timeout=0.2)


def test_unsafe_member_rejected(tmp_path: Path, server: Server, source_store: Path) -> None:
    server.state.payload = _zip_dir(source_store, MEMBER, {f"{MEMBER}/../../../evil": b"boom"})
    out = tmp_path / "out"
    with pytest.raises(ArtifactError, match=r"unsafe member path .*\.\./evil"):
        download_dataset(dataset_source("pusht"), out, url=server.url)
    assert _leftovers(out) == []
    assert not list(tmp_path.rglob("evil"))


def test_absolute_member_rejected(tmp_path: Path, server: Server, source_store: Path) -> None:
    server.state.payload = _zip_dir(source_store, MEMBER, {"/tmp/evil": b"boom"})
    with pytest.raises(ArtifactError, match="unsafe member path"):
        download_dataset(dataset_source("pusht"), tmp_path, url=server.url)
    assert _leftovers(tmp_path) == []


def test_missing_member(tmp_path: Path, server: Server, source_store: Path) -> None:
    server.state.payload = _zip_dir(source_store, "other/store.zarr")
    with pytest.raises(ArtifactError, match=rf"no '{re.escape(MEMBER)}' in the archive"):
        download_dataset(dataset_source("pusht"), tmp_path, url=server.url)
    assert _leftovers(tmp_path) == []


def test_not_a_zip(tmp_path: Path, server: Server) -> None:
    server.state.payload = b"<html>not a zip</html>"
    with pytest.raises(ArtifactError, match="not a readable zip"):
        download_dataset(dataset_source("pusht"), tmp_path, url=server.url)
    assert _leftovers(tmp_path) == []


def test_member_not_a_store(tmp_path: Path, server: Server) -> None:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        zf.writestr(f"{MEMBER}/junk.txt", "hello")
    server.state.payload = buffer.getvalue()
    with pytest.raises(ArtifactError, match="not a valid episode store"):
        download_dataset(dataset_source("pusht"), tmp_path, url=server.url)
    assert _leftovers(tmp_path) == []


# ----- the pinned content fingerprint -------------------------------------------------------
def _entry(url: str, fingerprint: str) -> RemoteDataset:
    return RemoteDataset(
        name="tiny",
        url=url,
        archive_sha256=None,
        member=MEMBER,
        content_fingerprint=fingerprint,
        licence="test",
        description="a test store",
    )


def test_pinned_fingerprint_checked(
    tmp_path: Path, server: Server, archive: Archive, monkeypatch: pytest.MonkeyPatch
) -> None:
    result = download_dataset(_entry(server.url, archive.fingerprint), tmp_path)
    assert result.content_fingerprint == archive.fingerprint

    with pytest.raises(ArtifactError, match="content fingerprint mismatch"):
        download_dataset(_entry(server.url, "0" * 64), tmp_path / "again")
    assert _leftovers(tmp_path / "again") == []


def test_custom_url_skips_fingerprint(
    tmp_path: Path, server: Server, archive: Archive, monkeypatch: pytest.MonkeyPatch
) -> None:
    result = download_dataset(
        _entry("http://127.0.0.1:1/never-used.zip", "0" * 64), tmp_path, url=server.url
    )
    assert result.content_fingerprint == archive.fingerprint


# ----- the command line ---------------------------------------------------------------------
def test_cli_download_interrupted_then_resumed(
    cli, tmp_path: Path, server: Server, archive: Archive
) -> None:
    server.state.drop_after = 60_000
    args = [
        "data",
        "download",
        "pusht",
        "--out",
        tmp_path,
        "--url",
        server.url,
        "--sha256",
        archive.sha256,
    ]
    failed = cli(*args)
    assert failed.code == 6
    assert failed.stderr.startswith("error: download of ") and failed.stderr.count("\n") == 1
    assert "Traceback" not in failed.stderr
    assert not (tmp_path / STORE_NAME).exists()
    done = cli(*args)
    assert done.code == 0, done.stderr
    assert f"archive sha256 {archive.sha256}" in done.stdout
    assert server.state.ranges[-1] == "bytes=60000-"
    assert EpisodeStore.open(tmp_path / STORE_NAME).fingerprint() == archive.fingerprint
