from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.store import FORMAT_NAME, EpisodeStore, episode_starts, iter_episodes
from vqbet_cli.errors import DataError


def _episode(rng: np.random.Generator, length: int) -> dict[str, np.ndarray]:
    return {
        "obs": rng.normal(size=(length, 4)).astype(np.float32),
        "action": rng.normal(size=(length, 2)).astype(np.float32),
    }


def _make(path: Path, lengths: list[int], seed: int = 0) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    episodes = [_episode(rng, n) for n in lengths]
    with EpisodeStore.create(
        path, env="pusht", fps=10, obs_keys=["obs"], action_keys=["action"]
    ) as store:
        for i, episode in enumerate(episodes):
            store.append_episode(episode, meta={"mode": np.int64(i % 2)})
    return episodes


def test_round_trip_keeps_every_value_and_attribute(tmp_path: Path) -> None:
    episodes = _make(tmp_path / "s.zarr", [5, 7, 3])
    store = EpisodeStore.open(tmp_path / "s.zarr")
    assert store.is_native and store.attrs["format"] == FORMAT_NAME
    assert (store.env, store.fps, store.role("obs"), store.role("action")) == (
        "pusht",
        10,
        ["obs"],
        ["action"],
    )
    assert store.n_episodes == 3 and store.n_steps == 15
    assert store.episode_ends.tolist() == [5, 12, 15]
    assert store.lengths.tolist() == [5, 7, 3]
    for i, expected in enumerate(episodes):
        got = store.episode(i)
        for key in expected:
            np.testing.assert_array_equal(got[key], expected[key])
    assert store.meta("mode").tolist() == [0, 1, 0]
    assert [e["obs"].shape[0] for e in iter_episodes(store)] == [5, 7, 3]


def test_episode_starts_are_the_previous_ends(tmp_path: Path) -> None:
    assert episode_starts(np.array([5, 12, 15])).tolist() == [0, 5, 12]
    assert episode_starts(np.array([4])).tolist() == [0]
    _make(tmp_path / "s.zarr", [5, 7, 3])
    store = EpisodeStore.open(tmp_path / "s.zarr")
    assert store.episode_starts.tolist() == [0, 5, 12]
    assert store.episode_starts.dtype == np.int64


def test_iter_episodes_matches_episode_reads_across_block_boundaries(tmp_path: Path) -> None:
    episodes = _make(tmp_path / "s.zarr", [4, 9, 1, 6, 3])
    store = EpisodeStore.open(tmp_path / "s.zarr")
    # A tiny block forces many refills and partial tails.
    for got, expected in zip(iter_episodes(store, block_bytes=16), episodes, strict=True):
        np.testing.assert_array_equal(got["action"], expected["action"])


def test_reads_see_buffered_episodes(tmp_path: Path) -> None:
    store = EpisodeStore.create(tmp_path / "s.zarr", env=None, fps=None)
    store.append_episode({"x": np.arange(4.0)[:, None]})
    assert store.read("x").ravel().tolist() == [0, 1, 2, 3]
    store.close()


def test_append_mode_drops_rows_of_an_unfinished_episode(tmp_path: Path) -> None:
    _make(tmp_path / "s.zarr", [5, 7])
    import zarr

    group = zarr.open_group(str(tmp_path / "s.zarr"), mode="r+")
    group["data/obs"].resize((15, 4))  # as if an append died before recording its end
    with pytest.raises(DataError, match="not a valid episode store"):
        EpisodeStore.open(tmp_path / "s.zarr")
    store = EpisodeStore.open(tmp_path / "s.zarr", mode="a")
    assert store.n_steps == 12 and store.array("obs").shape[0] == 12


def test_appends_continue_an_existing_store(tmp_path: Path) -> None:
    _make(tmp_path / "s.zarr", [5])
    with EpisodeStore.open(tmp_path / "s.zarr", mode="a") as store:
        store.append_episode(_episode(np.random.default_rng(1), 3), meta={"mode": np.int64(1)})
    assert EpisodeStore.open(tmp_path / "s.zarr").episode_ends.tolist() == [5, 8]


@pytest.mark.parametrize(
    "episode, message",
    [
        ({"obs": np.zeros((3, 4), np.float32)}, "differ from the store"),
        (
            {"obs": np.zeros((3, 5), np.float32), "action": np.zeros((3, 2), np.float32)},
            "step shape",
        ),
        (
            {"obs": np.zeros((3, 4), np.float32), "action": np.zeros((2, 2), np.float32)},
            "differ in length",
        ),
        (
            {"obs": np.zeros((0, 4), np.float32), "action": np.zeros((0, 2), np.float32)},
            "at least one step",
        ),
    ],
)
def test_bad_episodes_are_refused(tmp_path: Path, episode: dict, message: str) -> None:
    _make(tmp_path / "s.zarr", [5])
    with (
        EpisodeStore.open(tmp_path / "s.zarr", mode="a") as store,
        pytest.raises(DataError, match=message),
    ):
        store.append_episode(episode, meta={"mode": np.int64(0)})


def test_read_only_store_refuses_appends(tmp_path: Path) -> None:
    _make(tmp_path / "s.zarr", [5])
    store = EpisodeStore.open(tmp_path / "s.zarr")
    with pytest.raises(DataError, match="read-only"):
        store.append_episode(_episode(np.random.default_rng(0), 2))


def test_fingerprint_depends_on_content_not_chunking(tmp_path: Path) -> None:
    from tests.conftest import write_dp_store

    data = {"action": np.arange(40, dtype=np.float32).reshape(20, 2)}
    a = write_dp_store(tmp_path / "a.zarr", data, np.array([8, 20]), chunk_rows=3)
    b = write_dp_store(tmp_path / "b.zarr", data, np.array([8, 20]), chunk_rows=16)
    data["action"][5, 1] += 1
    c = write_dp_store(tmp_path / "c.zarr", data, np.array([8, 20]), chunk_rows=16)
    fa, fb, fc = (EpisodeStore.open(p).fingerprint() for p in (a, b, c))
    assert fa == fb != fc and len(fa) == 64


def test_diffusion_policy_buffer_opens_as_it_is(pusht_zarr: Path) -> None:
    store = EpisodeStore.open(pusht_zarr)
    assert not store.is_native
    assert store.n_episodes == 206 and store.n_steps == 25650
    assert store.keys == ["action", "img", "keypoint", "n_contacts", "state"]
    assert store.episode(0, ["state"])["state"].shape == (int(store.lengths[0]), 5)


@pytest.mark.parametrize("make", ["missing", "file", "plain_dir"])
def test_open_explains_what_is_not_a_store(tmp_path: Path, make: str) -> None:
    path = tmp_path / "x"
    if make == "file":
        path.write_text("hello")
    elif make == "plain_dir":
        path.mkdir()
    with pytest.raises(DataError, match="no such file|not a Zarr store"):
        EpisodeStore.open(path)


# ----- a full disk and a refused read name the store ------------------------------------------
def fill_disk_under(monkeypatch: pytest.MonkeyPatch, folder: Path) -> None:
    """Make every file opened for writing under `folder` land on /dev/full: its writes fail
    with a real ENOSPC from the kernel, which names no file."""
    import io

    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full on this system")
    real_open = io.open

    def open_on_a_full_disk(file: object, mode: str = "r", *args: object, **kwargs: object):
        inside = isinstance(file, str | Path) and Path(file).is_relative_to(folder)
        if inside and any(flag in mode for flag in "wax+"):
            return real_open("/dev/full", mode.replace("x", "w"), *args, **kwargs)
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(io, "open", open_on_a_full_disk)


def test_writes_to_a_full_disk_name_the_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    path = tmp_path / "s.zarr"
    store = EpisodeStore.create(path, env=None, fps=10, obs_keys=["obs"], action_keys=["action"])
    fill_disk_under(monkeypatch, tmp_path)
    store.append_episode(_episode(np.random.default_rng(0), 5))
    with pytest.raises(OSError) as caught:
        store.close()
    assert (caught.value.errno, caught.value.filename) == (errno.ENOSPC, str(path))
    with pytest.raises(OSError) as caught:
        EpisodeStore.create(tmp_path / "t.zarr", env=None, fps=10)
    assert (caught.value.errno, caught.value.filename) == (errno.ENOSPC, str(tmp_path / "t.zarr"))


def test_a_refused_read_is_the_systems_not_a_corrupt_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import io

    _make(tmp_path / "s.zarr", [5, 7])
    store = EpisodeStore.open(tmp_path / "s.zarr")
    chunks = tmp_path / "s.zarr" / "data" / "action"
    real_open = io.open

    def refuse_chunks(file: object, mode: str = "r", *args: object, **kwargs: object):
        if isinstance(file, str | Path) and Path(file).parent == chunks:
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(io, "open", refuse_chunks)
    # Not a DataError ("cannot decode the chunk"): the file is there, the system refused it.
    with pytest.raises(PermissionError) as caught:
        store.read("action")
    assert Path(caught.value.filename).parent == chunks
