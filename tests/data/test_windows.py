from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import write_dp_store
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.windows import iter_windows, window_starts, window_step_indices


def test_windows_stay_inside_episodes_without_padding() -> None:
    ends = np.array([5, 8])
    windows = window_starts(ends, length=3)
    assert windows.tolist() == [[0, 0], [0, 1], [0, 2], [1, 0]]
    idx = window_step_indices(ends, windows, 3)
    assert idx.tolist() == [[0, 1, 2], [1, 2, 3], [2, 3, 4], [5, 6, 7]]


def test_padding_repeats_the_first_and_last_steps() -> None:
    ends = np.array([3])
    windows = window_starts(ends, length=3, pad_before=2, pad_after=1)
    assert windows[:, 1].tolist() == [-2, -1, 0, 1]
    idx = window_step_indices(ends, windows, 3)
    assert idx.tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 2]]


def test_episodes_shorter_than_a_window_give_none() -> None:
    assert window_starts(np.array([2, 10]), length=4)[:, 0].tolist() == [1] * 5


def test_bad_lengths_are_refused() -> None:
    with pytest.raises(ValueError):
        window_starts(np.array([3]), length=0)


def test_iter_windows_batches_and_shuffles_reproducibly(tmp_path: Path) -> None:
    x = np.arange(12, dtype=np.float32)[:, None]
    store = EpisodeStore.open(write_dp_store(tmp_path / "s.zarr", {"x": x}, np.array([6, 12])))
    batches = list(iter_windows(store, ["x"], 2, batch_size=4))
    assert [b["x"].shape for b in batches] == [(4, 2, 1), (4, 2, 1), (2, 2, 1)]
    first = np.concatenate([b["x"] for b in batches])[:, :, 0]
    assert first[:5].tolist() == [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]
    a = next(iter_windows(store, ["x"], 2, shuffle=True, seed=7))["x"]
    b = next(iter_windows(store, ["x"], 2, shuffle=True, seed=7))["x"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, first[: len(a), :, None])
