"""LeRobot v3 export and import: the layout written, the round trip, and bad datasets
refused in one line with nothing written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.lerobot_export import export_lerobot, feature_names
from vqbet_cli.data.lerobot_import import import_lerobot
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.errors import DataError, OutputExistsError, UsageError

pa = pytest.importorskip("pyarrow")
pytest.importorskip("av")
import pyarrow.parquet as pq  # noqa: E402

LENGTHS = (7, 4, 9)
SIZE = 32


def _frames(n: int, seed: int) -> np.ndarray:
    """Smooth colour ramps that move a little each frame: little codec loss."""
    y, x = np.mgrid[0:SIZE, 0:SIZE]
    frames = [
        np.stack([40 + x * 3 + t * 2 + seed * 10, 30 + y * 3 + t, 100 + 0 * x], -1)
        for t in range(n)
    ]
    return np.asarray(frames, dtype=np.uint8)


def make_store(path: Path, lengths=LENGTHS, fps: float | None = 10.0) -> Path:
    store = EpisodeStore.create(
        path,
        env="pusht",
        fps=fps,
        obs_keys=["obs"],
        action_keys=["action"],
        image_keys=["img"],
        attrs={"tasks": ["push", "pull"]},
    )
    rng = np.random.default_rng(0)
    for index, n in enumerate(lengths):
        store.append_episode(
            {
                "obs": rng.normal(size=(n, 3)).astype(np.float32),
                "action": rng.normal(size=(n, 2)).astype(np.float32),
                "keypoint": rng.normal(size=(n, 2, 2)).astype(np.float32),
                "img": _frames(n, index),
                "task_index": np.full(n, index % 2, dtype=np.int64),
            }
        )
    store.close()
    return path


@pytest.fixture
def store(tmp_path: Path) -> Path:
    return make_store(tmp_path / "src.zarr")


@pytest.fixture
def exported(store: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "lerobot"
    export_lerobot(store, dest)
    return dest


def test_export_writes_the_v3_layout(exported: Path) -> None:
    info = json.loads((exported / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(LENGTHS)
    features = info["features"]
    assert features["observation.state"] == {"dtype": "float32", "shape": [3], "names": None}
    assert features["observation.keypoint"]["shape"] == [4]
    video = features["observation.images.img"]
    assert video["dtype"] == "video" and video["shape"] == [SIZE, SIZE, 3]
    assert video["info"]["video.codec"] == "h264" and video["info"]["video.fps"] == 10
    episodes = pq.read_table(exported / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["length"] for e in episodes] == list(LENGTHS)
    assert [e["dataset_from_index"] for e in episodes] == [0, 7, 11]
    starts = [e["videos/observation.images.img/from_timestamp"] for e in episodes]
    assert starts == pytest.approx([0.0, 0.7, 1.1])
    assert [e["tasks"] for e in episodes] == [["push"], ["pull"], ["push"]]
    frames = pq.read_table(exported / "data/chunk-000/file-000.parquet")
    assert frames.column("index").to_pylist() == list(range(sum(LENGTHS)))
    assert frames.column("timestamp").to_pylist()[7:9] == pytest.approx([0.0, 0.1])
    tasks = pq.read_table(exported / "meta/tasks.parquet")
    assert tasks.column("__index_level_0__").to_pylist() == ["push", "pull"]
    assert b"pandas" in tasks.schema.metadata  # LeRobot reads the texts as pandas' index
    stats = json.loads((exported / "meta/stats.json").read_text())
    assert np.asarray(stats["observation.images.img"]["mean"]).shape == (3, 1, 1)


def test_a_round_trip_keeps_numbers_exactly_and_frames_within_the_codec(
    store: Path, exported: Path, tmp_path: Path
) -> None:
    back = tmp_path / "back.zarr"
    result = import_lerobot(exported, back)
    assert result.episodes == 3 and result.steps == sum(LENGTHS)
    assert validate_store(back) == []
    a, b = EpisodeStore.open(store), EpisodeStore.open(back)
    assert np.array_equal(a.episode_ends, b.episode_ends) and b.fps == 10.0
    assert np.array_equal(a.read("obs"), b.read("observation.state"))
    assert np.array_equal(a.read("action"), b.read("action"))
    assert np.array_equal(a.read("keypoint").reshape(-1, 4), b.read("observation.keypoint"))
    assert np.array_equal(a.read("task_index"), b.read("task_index"))
    assert b.attrs["tasks"] == ["push", "pull"]
    # `obs`: the observation.* numbers side by side, in info.json's order.
    expected = np.concatenate([b.read("observation.keypoint"), b.read("observation.state")], 1)
    assert np.array_equal(b.read("obs"), expected)
    assert b.role("image") == ["observation.images.img"] and b.role("action") == ["action"]
    diff = np.abs(a.read("img").astype(int) - b.read("observation.images.img").astype(int))
    assert diff.mean() < 2.5 and diff.max() <= 12  # yuv420p, crf 18: 1.6 and 7 measured
    assert list(b.meta("episode_index")) == [0, 1, 2]


def test_rename_gives_features_the_keys_an_environment_names(
    exported: Path, tmp_path: Path
) -> None:
    back = tmp_path / "back.zarr"
    import_lerobot(exported, back, rename={"observation.images.img": "img"}, env="pusht")
    store = EpisodeStore.open(back)
    assert "img" in store.keys and store.role("image") == ["img"] and store.env == "pusht"
    with pytest.raises(UsageError, match="names no feature observation.nope"):
        import_lerobot(exported, tmp_path / "x.zarr", rename={"observation.nope": "a"})
    with pytest.raises(UsageError, match="several arrays the key action"):
        import_lerobot(exported, tmp_path / "x.zarr", rename={"observation.state": "action"})


def test_one_observation_feature_is_the_observation_key_itself(tmp_path: Path) -> None:
    source = EpisodeStore.create(tmp_path / "one.zarr", env=None, fps=5.0, obs_keys=["obs"])
    source.append_episode({"obs": np.ones((3, 2), np.float32), "action": np.zeros((3, 1))})
    source.close()
    export_lerobot(tmp_path / "one.zarr", tmp_path / "lr")
    import_lerobot(tmp_path / "lr", tmp_path / "back.zarr", rename={"observation.state": "pos"})
    back = EpisodeStore.open(tmp_path / "back.zarr")
    assert back.role("obs") == ["pos"] and "obs" not in back.keys  # no copy of the numbers
    assert np.array_equal(back.read("pos"), np.ones((3, 2), np.float32))


def test_export_names_follow_lerobot_conventions(store: Path) -> None:
    names = feature_names(EpisodeStore.open(store))
    assert names == {
        "action": "action",
        "img": "observation.images.img",
        "keypoint": "observation.keypoint",
        "obs": "observation.state",
    }


def test_export_needs_a_whole_number_fps(tmp_path: Path) -> None:
    source = make_store(tmp_path / "nofps.zarr", fps=None)
    with pytest.raises(UsageError, match="whole-number fps"):
        export_lerobot(source, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    export_lerobot(source, tmp_path / "out", fps=10)
    assert json.loads((tmp_path / "out/meta/info.json").read_text())["fps"] == 10


def assert_refused(exported: Path, tmp_path: Path, match: str) -> None:
    dest = tmp_path / "refused.zarr"
    with pytest.raises(DataError, match=match):
        import_lerobot(exported, dest)
    assert not dest.exists()
    assert not list(tmp_path.glob(".refused*")), "a partial store was left behind"


def test_a_missing_parquet_file_is_refused(exported: Path, tmp_path: Path) -> None:
    (exported / "data/chunk-000/file-000.parquet").unlink()
    assert_refused(exported, tmp_path, "file-000.parquet: missing")


def test_a_missing_video_is_refused(exported: Path, tmp_path: Path) -> None:
    shutil.rmtree(exported / "videos")
    assert_refused(exported, tmp_path, r"file-000.mp4: missing \(episode 0's")


def test_a_video_with_fewer_frames_than_rows_is_refused(exported: Path, tmp_path: Path) -> None:
    from vqbet_cli.data.video import FrameWriter

    path = exported / "videos/observation.images.img/chunk-000/file-000.mp4"
    writer = FrameWriter(path, 10)
    writer.write(_frames(sum(LENGTHS) - 3, 0))
    writer.close()
    assert_refused(exported, tmp_path, "episode 2 needs 9 frames from 1.1000 s")


def test_an_unknown_codec_is_refused(exported: Path, tmp_path: Path) -> None:
    info_path = exported / "meta/info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.images.img"]["info"]["video.codec"] = "nosuchcodec"
    info_path.write_text(json.dumps(info))
    assert_refused(exported, tmp_path, "encoded as 'nosuchcodec'")


def test_older_layouts_say_which_version_they_are(exported: Path, tmp_path: Path) -> None:
    info_path = exported / "meta/info.json"
    info = json.loads(info_path.read_text())
    info["codebase_version"] = "v2.1"
    info_path.write_text(json.dumps(info))
    assert_refused(exported, tmp_path, "version v2.1; this importer reads v3.x")
    info_path.unlink()
    assert_refused(exported, tmp_path, "not a LeRobot dataset")


def _rewrite_frames(exported: Path, column: str, change) -> None:
    path = exported / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    index = table.column_names.index(column)
    pq.write_table(table.set_column(index, column, change(table.column(column))), path)


def test_timestamps_off_the_fps_are_refused(exported: Path, tmp_path: Path) -> None:
    _rewrite_frames(
        exported,
        "timestamp",
        lambda c: pa.array(np.asarray(c.to_numpy() * 1.5, dtype=np.float32)),
    )
    assert_refused(exported, tmp_path, "frame 1 has timestamp 0.1500 s, 10 fps puts it at 0.1")


def test_rows_that_disagree_with_the_episode_table_are_refused(
    exported: Path, tmp_path: Path
) -> None:
    _rewrite_frames(exported, "episode_index", lambda c: pa.array(np.zeros(len(c), np.int64)))
    assert_refused(exported, tmp_path, "episode 1's rows hold frames of episode 0")


def test_nan_is_refused(exported: Path, tmp_path: Path) -> None:
    def poison(column):
        values = np.asarray(column.to_pylist(), dtype=np.float32)
        values[5, 1] = np.nan
        return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), 3)

    _rewrite_frames(exported, "observation.state", poison)
    assert_refused(exported, tmp_path, "NaN or inf in episode 0 at step 5")


def test_an_existing_store_is_kept_without_force(exported: Path, store: Path) -> None:
    before = EpisodeStore.open(store).fingerprint()
    with pytest.raises(OutputExistsError):
        import_lerobot(exported, store)
    assert EpisodeStore.open(store).fingerprint() == before


def test_the_cli_exports_imports_and_refuses_in_one_line(cli, store: Path, tmp_path: Path) -> None:
    out = tmp_path / "lr"
    result = cli("data", "export", store, "--format", "lerobot", "--out", out)
    assert result.code == 0, result.stderr
    assert "3 episodes, 20 frames" in result.stdout
    back = tmp_path / "back.zarr"
    result = cli(
        "data", "import", out, "--format", "lerobot", "--out", back,
        "--rename", "observation.images.img=img", "--env", "pusht",
    )  # fmt: skip
    assert result.code == 0, result.stderr
    assert "img" in EpisodeStore.open(back).keys
    result = cli("data", "import", tmp_path, "--format", "lerobot", "--out", tmp_path / "x")
    assert result.code == 3 and result.stderr.count("\n") == 1, result.stderr
    assert "not a LeRobot dataset" in result.stderr and not (tmp_path / "x").exists()
    result = cli("data", "import", out, "--format", "lerobot", "--out", tmp_path / "x",
                 "--rename", "bad")  # fmt: skip
    assert result.code == 2 and "is not NAME=KEY" in result.stderr
    result = cli("data", "export", store, "--format", "parquet", "--out", tmp_path / "y")
    assert result.code == 2 and "unknown export format 'parquet'" in result.stderr
