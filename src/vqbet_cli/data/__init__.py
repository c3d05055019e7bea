"""Datasets: the episode store on Zarr, its checks and statistics, windows, importers."""

from vqbet_cli.data.store import FORMAT_NAME, SCHEMA_VERSION, EpisodeStore, iter_episodes

__all__ = ["FORMAT_NAME", "SCHEMA_VERSION", "EpisodeStore", "iter_episodes"]
