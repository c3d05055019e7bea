"""Shared fixtures: the real PushT demos (skipped when absent), small stores, the CLI."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tests.train.conftest import TINY_CONFIG, make_store

REPO = Path(__file__).resolve().parents[1]
PUSHT_ZARR = Path(
    os.environ.get("VQBET_PUSHT_ZARR", REPO.parent / "shared/data/pusht/pusht_cchi_v7_replay.zarr")
)


@pytest.fixture(scope="session")
def pusht_zarr() -> Path:
    """The 206 real PushT human demos, read in place (never copied into the repo)."""
    if not (PUSHT_ZARR / "meta" / "episode_ends").exists():
        pytest.skip(f"PushT demos not found at {PUSHT_ZARR} (set VQBET_PUSHT_ZARR)")
    return PUSHT_ZARR


def write_dp_store(
    path: Path, arrays: dict[str, np.ndarray], episode_ends: np.ndarray, chunk_rows: int = 16
) -> Path:
    """A Diffusion-Policy style replay buffer (Zarr v2, no attributes), as their tools write it."""
    import numcodecs
    import zarr

    group = zarr.open_group(str(path), mode="w", zarr_format=2)
    compressor = numcodecs.Blosc(cname="zstd", clevel=5, shuffle=2)
    for key, value in arrays.items():
        group.create_array(
            f"data/{key}", data=value, chunks=(chunk_rows, *value.shape[1:]), compressors=compressor
        )
    group.create_array(
        "meta/episode_ends",
        data=np.asarray(episode_ends, dtype=np.int64),
        chunks=(64,),
        compressors=compressor,
    )
    return path


def synthetic_pusht_arrays(
    lengths: list[int], seed: int = 0, images: bool = False
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int(sum(lengths))
    arrays = {
        "state": rng.uniform(50, 450, size=(n, 5)).astype(np.float32),
        "keypoint": rng.uniform(0, 512, size=(n, 9, 2)).astype(np.float32),
        "action": rng.uniform(0, 512, size=(n, 2)).astype(np.float32),
        "n_contacts": rng.integers(0, 3, size=(n, 1)).astype(np.float32),
    }
    if images:
        arrays["img"] = rng.integers(0, 256, size=(n, 8, 8, 3)).astype(np.float32)
    return arrays, np.cumsum(lengths).astype(np.int64)


@pytest.fixture
def dp_store(tmp_path: Path) -> Path:
    """A small synthetic Diffusion-Policy PushT buffer: 3 episodes of 20, 30, 25 steps."""
    arrays, ends = synthetic_pusht_arrays([20, 30, 25], images=True)
    return write_dp_store(tmp_path / "dp.zarr", arrays, ends)


@pytest.fixture(scope="session")
def pusht_subset(pusht_zarr: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 6 real PushT episodes as a Diffusion-Policy buffer in a temporary folder."""
    import zarr

    root = zarr.open_group(str(pusht_zarr), mode="r")
    ends = root["meta/episode_ends"][:6]
    arrays = {key: root[f"data/{key}"][: ends[-1]] for key in root["data"].array_keys()}
    return write_dp_store(tmp_path_factory.mktemp("subset") / "pusht6.zarr", arrays, ends, 161)


@dataclass
class CliResult:
    code: int
    stdout: str
    stderr: str


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., CliResult]:
    """Run `vqbet ARGS...` in-process and capture its exit code and output."""
    from vqbet_cli.cli.app import run

    def invoke(*args: object) -> CliResult:
        capsys.readouterr()
        code = run([str(a) for a in args])
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return invoke


# Tiny training data and config (tests/train/conftest.py builds them), for any test folder.
@pytest.fixture
def tiny_data(tmp_path: Path) -> Path:
    return make_store(tmp_path / "tiny.zarr")


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_CONFIG)
    return path


# A base run for the ablation and comparison tests.
def _blockpush_tiny() -> str:
    """TINY_CONFIG at BlockPush's shapes (chunk 1), shorter, and with no holdout."""
    import yaml

    cfg = yaml.safe_load(TINY_CONFIG)
    cfg["tokenizer"].update(chunk=1, holdout_fraction=0.0)
    cfg["policy"].update(obs_window=2)
    cfg["train"].update(steps=12, checkpoint_every=6, log_every=6)
    return yaml.safe_dump(cfg)


@pytest.fixture
def base_run(cli, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A tiny VQ-BeT run on 6 BlockPush demos, trained in `tmp_path`: the base of ablation
    and comparison tests."""
    from vqbet_cli.collect.episodes import collect_episodes

    monkeypatch.chdir(tmp_path)
    collect_episodes("blockpush", tmp_path / "demos.zarr", 6, seed=0)
    (tmp_path / "tiny.yaml").write_text(_blockpush_tiny())
    run = Path("runs") / "base"
    result = cli(
        "train", "--data", "demos.zarr", "--run", run, "--config", "tiny.yaml", "--device", "cpu"
    )
    assert result.code == 0, result.stderr
    return run


@pytest.fixture
def run_queue(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """Point the reader at a fake /proc/loadavg whose run queue holds `running` tasks."""

    from vqbet_cli import cpu_load

    def set_running(running: int, cores: int = 2) -> None:
        fake = tmp_path / "loadavg"
        fake.write_text(f"1.90 2.80 2.70 {running}/127 5262\n")
        monkeypatch.setattr(cpu_load, "LOADAVG", fake)
        monkeypatch.setattr(cpu_load, "usable_cores", lambda: cores)

    return set_running
