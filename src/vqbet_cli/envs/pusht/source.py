"""Where the PushT human demonstrations are published (`vqbet data download pusht`)."""

from __future__ import annotations

from vqbet_cli.data.sources import RemoteDataset

SOURCE = RemoteDataset(
    name="pusht",
    url="https://diffusion-policy.cs.columbia.edu/data/training/pusht.zip",
    # Not pinned: the archive could not be fetched from the offline machine this entry
    # was written on, so its hash is unknown. The extracted content is pinned instead
    # (below), which is what matters for reproducibility.
    archive_sha256=None,
    member="pusht/pusht_cchi_v7_replay.zarr",
    # EpisodeStore.fingerprint() of the v7 replay buffer (the same release as the archive's
    # content), computed from a local copy of the store.
    content_fingerprint="3100faef1d490ceb54f9981ba78ecc7c6a90a3a7883651470d7b12c299a25734",
    licence="MIT (Columbia AI & Robotics Lab)",
    description=(
        "Push-T: 206 human demonstrations pushing a T-shaped block into a target pose "
        "(Diffusion Policy, Chi et al. 2023), low-dimensional state replay buffer."
    ),
)
