from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.conftest import write_dp_store
from vqbet_cli.data.stats import key_stats, store_stats
from vqbet_cli.data.store import EpisodeStore


def test_streamed_statistics_equal_numpy_over_many_chunks(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    vec = (rng.normal(size=(103, 3)) * [1, 10, 100] + [5, -3, 1000]).astype(np.float32)
    img = rng.integers(0, 255, size=(103, 4, 4, 3)).astype(np.uint8)
    path = write_dp_store(
        tmp_path / "s.zarr", {"vec": vec, "img": img}, np.array([50, 103]), chunk_rows=7
    )
    stats = store_stats(EpisodeStore.open(path))
    v = vec.astype(np.float64)
    s = stats["vec"]
    np.testing.assert_allclose(s.dim_mean, v.mean(0), rtol=1e-10)
    np.testing.assert_allclose(s.dim_std, v.std(0), rtol=1e-9)
    np.testing.assert_allclose(
        [s.mean, s.std, s.min, s.max], [v.mean(), v.std(), v.min(), v.max()], rtol=1e-9
    )
    i = stats["img"]
    assert i.dim_mean is None  # too many numbers per step for per-dimension figures
    np.testing.assert_allclose([i.mean, i.std], [img.mean(), img.std()], rtol=1e-9)
    assert (i.min, i.max, i.shape, i.dtype) == (img.min(), img.max(), (4, 4, 3), "uint8")


def test_non_finite_values_are_counted_and_left_out(tmp_path: Path) -> None:
    x = np.arange(10, dtype=np.float32).reshape(5, 2)
    x[2, 1] = np.nan
    path = write_dp_store(tmp_path / "s.zarr", {"x": x}, np.array([5]))
    s = key_stats(EpisodeStore.open(path), "x")
    assert s.nonfinite == 1
    assert s.max == 9.0 and np.isfinite(s.mean)
