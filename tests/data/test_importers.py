from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import synthetic_pusht_arrays, write_dp_store
from vqbet_cli.data.importers import import_npz
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.envs.registry import get_importer
from vqbet_cli.errors import DataError, OutputExistsError, UnknownNameError


def test_pusht_import_is_lossless_and_adds_the_20_number_observation(
    pusht_subset: Path, tmp_path: Path
) -> None:
    result = get_importer("diffusion-policy")(pusht_subset, tmp_path / "out.zarr")
    src, out = EpisodeStore.open(pusht_subset), EpisodeStore.open(tmp_path / "out.zarr")
    assert (result.episodes, result.steps) == (src.n_episodes, src.n_steps)
    assert out.is_native and out.env == "pusht" and out.fps == 10
    assert (out.role("obs"), out.role("action"), out.role("image")) == (
        ["obs"],
        ["action"],
        ["img"],
    )
    np.testing.assert_array_equal(out.episode_ends, src.episode_ends)
    for key in src.keys:
        np.testing.assert_array_equal(out.read(key), src.read(key))
        # Camera frames become uint8 pixels (the buffer's floats are whole numbers 0..255).
        expected = np.uint8 if key == "img" else src.array(key).dtype
        assert out.array(key).dtype == expected
    obs, kp, state = out.read("obs"), src.read("keypoint"), src.read("state")
    assert obs.shape == (src.n_steps, 20)
    np.testing.assert_array_equal(obs[:, 0], kp[:, 0, 0])
    np.testing.assert_array_equal(obs[:, 1], kp[:, 0, 1])
    np.testing.assert_array_equal(obs[:, 16:18], kp[:, 8])
    np.testing.assert_array_equal(obs[:, 18:], state[:, :2])
    assert validate_store(tmp_path / "out.zarr") == []


def test_import_with_nan_writes_nothing(tmp_path: Path) -> None:
    arrays, ends = synthetic_pusht_arrays([10, 10])
    arrays["action"][14, 0] = np.nan
    src = write_dp_store(tmp_path / "src.zarr", arrays, ends)
    with pytest.raises(DataError, match="NaN or inf in episode 1 at step 4"):
        get_importer("diffusion-policy")(src, tmp_path / "out.zarr")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src.zarr"]


def test_existing_output_is_kept_without_force_and_replaced_with_it(
    dp_store: Path, tmp_path: Path
) -> None:
    dest = tmp_path / "out.zarr"
    dest.mkdir()
    (dest / "precious.txt").write_text("keep me")
    with pytest.raises(OutputExistsError, match="--force"):
        get_importer("diffusion-policy")(dp_store, dest)
    assert (dest / "precious.txt").read_text() == "keep me"
    get_importer("diffusion-policy")(dp_store, dest, force=True)
    assert not (dest / "precious.txt").exists()
    assert EpisodeStore.open(dest).n_episodes == 3


def test_npz_import_assigns_roles_by_name(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    np.savez(
        tmp_path / "d.npz",
        obs=rng.normal(size=(9, 3)),
        action=rng.normal(size=(9, 2)),
        goal_pos=rng.normal(size=(9, 2)),
        episode_lengths=np.array([4, 5]),
    )
    import_npz(tmp_path / "d.npz", tmp_path / "o.zarr", env="kitchen", fps=12.5)
    store = EpisodeStore.open(tmp_path / "o.zarr")
    assert store.episode_ends.tolist() == [4, 9]
    assert (store.role("obs"), store.role("action"), store.role("goal")) == (
        ["obs"],
        ["action"],
        ["goal_pos"],
    )
    assert (store.env, store.fps) == ("kitchen", 12.5)


@pytest.mark.parametrize(
    "arrays, message",
    [
        ({"obs": np.zeros((4, 2))}, "episode_ends"),
        ({"obs": np.zeros((4, 2)), "episode_ends": np.array([3, 2])}, "strictly increasing"),
        ({"obs": np.zeros((4, 2)), "episode_ends": np.array([2, 5])}, "episodes end at 5"),
    ],
)
def test_bad_npz_files(tmp_path: Path, arrays: dict, message: str) -> None:
    np.savez(tmp_path / "d.npz", **arrays)
    with pytest.raises(DataError, match=message):
        import_npz(tmp_path / "d.npz", tmp_path / "o.zarr")
    assert not (tmp_path / "o.zarr").exists()


@pytest.mark.parametrize("content", [b"garbage\n", b"\x80\x04K\x01."])  # text, a pickle
def test_a_file_that_is_not_an_npz_archive_is_named_so(tmp_path: Path, content: bytes) -> None:
    (tmp_path / "d.npz").write_bytes(content)
    with pytest.raises(DataError, match=r"d.npz: not an .npz archive \(a zip of .npy arrays"):
        import_npz(tmp_path / "d.npz", tmp_path / "o.zarr")
    np.save(tmp_path / "one.npy", np.zeros(3))  # a single array is not an archive either
    with pytest.raises(DataError, match="not an .npz archive"):
        import_npz(tmp_path / "one.npy", tmp_path / "o.zarr")
    assert not (tmp_path / "o.zarr").exists()


def test_unknown_format() -> None:
    with pytest.raises(UnknownNameError, match="unknown import format 'hdf5'"):
        get_importer("hdf5")


def _npz_with_frames(path: Path, frames: np.ndarray) -> Path:
    steps = len(frames)
    np.savez(
        path,
        obs=np.zeros((steps, 2), np.float32),
        action=np.zeros((steps, 2), np.float32),
        img=frames,
        episode_ends=np.array([steps]),
    )
    return path


def test_camera_frames_are_stored_as_uint8_pixels(tmp_path: Path) -> None:
    frames = np.random.default_rng(0).integers(0, 256, (4, 8, 8, 3)).astype(np.float32)
    source = _npz_with_frames(tmp_path / "frames.npz", frames)
    import_npz(source, tmp_path / "out.zarr")
    out = EpisodeStore.open(tmp_path / "out.zarr")
    assert out.role("image") == ["img"] and out.array("img").dtype == np.uint8
    np.testing.assert_array_equal(out.read("img"), frames.astype(np.uint8))
    assert validate_store(tmp_path / "out.zarr") == []


@pytest.mark.parametrize(
    ("frames", "message"),
    [
        (np.full((4, 8, 8, 3), 0.5, np.float32), "8-bit pixels"),
        (np.zeros((4, 8, 8, 2), np.uint8), "height, width, 1 or 3"),
        (np.zeros((4, 8, 8), np.uint8), "height, width, 1 or 3"),
    ],
)
def test_frames_that_are_not_pixels_are_refused(
    tmp_path: Path, frames: np.ndarray, message: str
) -> None:
    source = _npz_with_frames(tmp_path / "frames.npz", frames)
    with pytest.raises(DataError, match=message):
        import_npz(source, tmp_path / "out.zarr")
    assert not (tmp_path / "out.zarr").exists()
