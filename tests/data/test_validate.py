from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr

from tests.conftest import synthetic_pusht_arrays, write_dp_store
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.errors import DataError


def _chunk_file(store: Path, key: str, index: int = 1) -> Path:
    array = store / "data" / key
    return next(p for p in sorted(array.iterdir()) if p.name.split(".")[0] == str(index))


def test_valid_stores_have_no_problems(dp_store: Path, tmp_path: Path) -> None:
    assert validate_store(dp_store) == []
    with EpisodeStore.create(tmp_path / "n.zarr", env="x", fps=5, obs_keys=["o"]) as store:
        store.append_episode({"o": np.zeros((3, 2), np.float32)})
    assert validate_store(tmp_path / "n.zarr") == []


def test_real_pusht_demos_are_valid(pusht_subset: Path) -> None:
    assert validate_store(pusht_subset) == []


def test_every_problem_is_reported(tmp_path: Path) -> None:
    arrays, _ = synthetic_pusht_arrays([10, 10, 10])
    arrays["action"][12, 1] = np.nan
    arrays["state"][3, 0] = np.inf
    path = write_dp_store(tmp_path / "bad.zarr", arrays, np.array([10, 25, 20]), chunk_rows=4)
    _chunk_file(path, "keypoint", 2).write_bytes(b"garbage")
    _chunk_file(path, "n_contacts", 3).unlink()
    problems = [str(p) for p in validate_store(path)]
    joined = "\n".join(problems)
    assert "not strictly increasing at episode 2" in joined
    assert "data/action has 30 steps but meta/episode_ends ends at 20" in joined
    assert "data/action: NaN or inf in 1 step(s), first at step 12" in joined
    assert "data/state: NaN or inf in 1 step(s), first at step 3" in joined
    assert "data/keypoint: 1 chunk(s) cannot be decoded" in joined
    assert "data/n_contacts: 1 chunk file(s) missing (first: 3.0)" in joined


def test_truncated_chunk_is_named(dp_store: Path) -> None:
    chunk = _chunk_file(dp_store, "action", 1)
    chunk.write_bytes(chunk.read_bytes()[:10])
    problems = [str(p) for p in validate_store(dp_store)]
    assert problems == [
        "data/action: 1 chunk(s) cannot be decoded (corrupt or truncated); first holds steps 16..31"
    ]
    with pytest.raises(
        DataError, match="data/action: cannot decode the chunk holding steps 16..31"
    ):
        EpisodeStore.open(dp_store).read("action")


def test_native_attributes_are_checked(tmp_path: Path) -> None:
    with EpisodeStore.create(tmp_path / "n.zarr", env="x", fps=5, obs_keys=["o", "missing"]) as s:
        s.append_episode({"o": np.zeros((3, 2), np.float32)})
    zarr.open_group(str(tmp_path / "n.zarr"), mode="r+").attrs.update({"version": 99, "fps": -1})
    problems = "\n".join(str(p) for p in validate_store(tmp_path / "n.zarr"))
    assert "obs_keys names 'missing'" in problems
    assert "schema version 99 is not supported" in problems
    assert "fps must be a positive number" in problems


def test_wrong_dtype_of_episode_ends(tmp_path: Path) -> None:
    path = write_dp_store(tmp_path / "s.zarr", {"a": np.zeros((4, 1), np.float32)}, np.array([4]))
    group = zarr.open_group(str(path), mode="r+")
    group.create_array("meta/episode_ends", data=np.array([4.0]), overwrite=True)
    assert any("integer" in str(p) for p in validate_store(path))


def test_an_image_key_must_hold_pixel_frames(tmp_path: Path) -> None:
    with EpisodeStore.create(
        tmp_path / "f.zarr", env="x", fps=5, obs_keys=["o"], image_keys=["img", "flat"]
    ) as store:
        store.append_episode(
            {
                "o": np.zeros((3, 2), np.float32),
                "img": np.zeros((3, 4, 4, 3), np.float32),  # floats, not pixels
                "flat": np.zeros((3, 4, 4), np.uint8),  # no channel axis
            }
        )
    problems = [str(p) for p in validate_store(tmp_path / "f.zarr")]
    assert problems == [
        "data/img: an image key must hold uint8 pixels, not float32",
        "data/flat: an image key must be (steps, height, width, 1 or 3), is (3, 4, 4)",
    ]
