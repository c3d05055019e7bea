"""Where a published dataset lives: its address, its hashes, its licence."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RemoteDataset:
    """A dataset published as a zip archive holding one Zarr store."""

    name: str
    url: str
    archive_sha256: str | None  # sha256 of the archive file; None = not pinned
    member: str  # path of the Zarr store inside the zip
    content_fingerprint: str | None  # EpisodeStore.fingerprint() once extracted; None = not pinned
    licence: str
    description: str
