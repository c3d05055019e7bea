from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.robomimic import import_robomimic
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.envs.registry import get_importer
from vqbet_cli.errors import DataError, OutputExistsError

h5py = pytest.importorskip("h5py")

# Steps per demo; demo_10 sorts before demo_2 lexically, not numerically.
LENGTHS = {0: 5, 2: 3, 10: 4, 1: 6}


def _demo_arrays(number: int, steps: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(number)
    return {
        "actions": rng.normal(size=(steps, 7)).astype(np.float32),
        "rewards": rng.integers(0, 2, size=steps).astype(np.float64),
        "dones": (np.arange(steps) == steps - 1).astype(np.int64),
        "states": rng.normal(size=(steps, 4)),
        "obs/robot0_eef_pos": rng.normal(size=(steps, 3)),
        "obs/object": rng.normal(size=(steps, 2)).astype(np.float32),
        "obs/agentview_image": rng.integers(0, 256, size=(steps, 4, 5, 3), dtype=np.uint8),
    }


def write_robomimic(
    path: Path, lengths: dict[int, int] = LENGTHS, *, mask: bool = True, edit=None
) -> dict[int, dict[str, np.ndarray]]:
    """A robomimic file in its documented layout; `edit(number, arrays)` alters a demo."""
    demos = {}
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["total"] = sum(lengths.values())
        data.attrs["env_args"] = json.dumps(
            {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}
        )
        for number, steps in lengths.items():
            arrays = _demo_arrays(number, steps)
            if edit is not None:
                edit(number, arrays)
            group = data.create_group(f"demo_{number}")
            group.attrs["num_samples"] = steps
            for name, value in arrays.items():
                group.create_dataset(name, data=value)
            demos[number] = arrays
        if mask:
            f.create_dataset("mask/train", data=np.array([b"demo_0", b"demo_10", b"demo_1"]))
            f.create_dataset("mask/valid", data=np.array([b"demo_2"]))
    return demos


@pytest.fixture
def source(tmp_path: Path) -> Path:
    write_robomimic(tmp_path / "low_dim.hdf5")
    return tmp_path / "low_dim.hdf5"


def test_every_demo_round_trips_in_numeric_order(tmp_path: Path) -> None:
    demos = write_robomimic(tmp_path / "d.hdf5")
    calls = []
    result = import_robomimic(
        tmp_path / "d.hdf5", tmp_path / "o.zarr", progress=lambda *a: calls.append(a)
    )
    store = EpisodeStore.open(tmp_path / "o.zarr")
    order = [0, 1, 2, 10]
    assert (result.episodes, result.steps) == (4, sum(LENGTHS.values()))
    assert calls == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert store.meta("demo_index").tolist() == order
    assert store.lengths.tolist() == [LENGTHS[n] for n in order]
    assert store.keys == sorted(
        ["action", "agentview_image", "done", "obs", "object", "reward", "robot0_eef_pos"]
    )
    assert (store.role("obs"), store.role("action"), store.role("image")) == (
        ["obs"],
        ["action"],
        ["agentview_image"],
    )
    assert store.array("action").dtype == np.float32
    assert store.array("agentview_image").dtype == np.uint8
    assert store.array("obs").dtype == np.float32
    for index, number in enumerate(order):
        episode, src = store.episode(index), demos[number]
        np.testing.assert_array_equal(episode["action"], src["actions"])
        np.testing.assert_array_equal(episode["reward"], src["rewards"])
        np.testing.assert_array_equal(episode["done"], src["dones"])
        for key in ("robot0_eef_pos", "object", "agentview_image"):
            np.testing.assert_array_equal(episode[key], src[f"obs/{key}"])
        # `obs`: the low-dim keys in sorted order (object before robot0_eef_pos).
        expected = np.concatenate([src["obs/object"], src["obs/robot0_eef_pos"]], axis=1)
        np.testing.assert_array_equal(episode["obs"], expected.astype(np.float32))
    attrs = store.attrs
    assert attrs["env"] is None and attrs["fps"] is None
    assert attrs["source"]["format"] == "robomimic"
    assert attrs["source"]["env_name"] == "Lift"
    assert attrs["source"]["filter"] is None
    assert attrs["source"]["obs_parts"] == [
        {"key": "object", "width": 2},
        {"key": "robot0_eef_pos", "width": 3},
    ]
    assert validate_store(tmp_path / "o.zarr") == []


def test_the_registry_offers_the_format(source: Path, tmp_path: Path) -> None:
    get_importer("robomimic")(source, tmp_path / "o.zarr", filter_key="valid")
    assert EpisodeStore.open(tmp_path / "o.zarr").meta("demo_index").tolist() == [2]


@pytest.mark.parametrize(("key", "numbers"), [("train", [0, 1, 10]), ("valid", [2])])
def test_a_filter_key_selects_its_demos(source: Path, tmp_path: Path, key, numbers) -> None:
    result = import_robomimic(source, tmp_path / "o.zarr", filter_key=key)
    store = EpisodeStore.open(tmp_path / "o.zarr")
    assert store.meta("demo_index").tolist() == numbers
    assert result.steps == sum(LENGTHS[n] for n in numbers)
    assert store.attrs["source"]["filter"] == key


def assert_refused(source: Path, dest: Path, match: str, **options) -> None:
    with pytest.raises(DataError, match=match) as error:
        import_robomimic(source, dest, **options)
    message = str(error.value)
    assert message.startswith(str(source)) and "\n" not in message
    assert not dest.exists()
    assert not any(p.name.startswith(dest.name) for p in dest.parent.iterdir())


def test_unknown_filter_key_names_the_known_ones(source: Path, tmp_path: Path) -> None:
    assert_refused(
        source,
        tmp_path / "o.zarr",
        r"no filter key 'test' \(filter keys: train, valid\); nothing was written",
        filter_key="test",
    )


def test_a_filter_on_a_file_without_mask(tmp_path: Path) -> None:
    write_robomimic(tmp_path / "d.hdf5", mask=False)
    assert_refused(tmp_path / "d.hdf5", tmp_path / "o.zarr", "no 'mask' group", filter_key="train")


def test_missing_file_not_hdf5_and_no_data_group(tmp_path: Path) -> None:
    assert_refused(tmp_path / "absent.hdf5", tmp_path / "o.zarr", "no such file")
    (tmp_path / "text.hdf5").write_text("not hdf5")
    assert_refused(tmp_path / "text.hdf5", tmp_path / "o.zarr", "cannot read as HDF5")
    with h5py.File(tmp_path / "empty.hdf5", "w") as f:
        f.create_group("mask")
    assert_refused(tmp_path / "empty.hdf5", tmp_path / "o.zarr", "no 'data' group")
    with h5py.File(tmp_path / "nodemo.hdf5", "w") as f:
        f.create_group("data")
    assert_refused(tmp_path / "nodemo.hdf5", tmp_path / "o.zarr", "no demo with steps selected")


def test_nan_in_the_last_demo_writes_nothing(tmp_path: Path) -> None:
    def edit(number: int, arrays: dict) -> None:
        if number == 10:
            arrays["obs/robot0_eef_pos"][2, 1] = np.nan

    write_robomimic(tmp_path / "d.hdf5", edit=edit)
    assert_refused(
        tmp_path / "d.hdf5",
        tmp_path / "o.zarr",
        r"data/demo_10/obs/robot0_eef_pos holds NaN or inf in episode 3 at step 2; "
        "nothing was written",
    )


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda arrays: arrays.update({"obs/object": arrays["obs/object"][:-1]}),
            r"data/demo_2/obs/object has 2 steps, data/demo_2/actions has 3",
        ),
        (lambda arrays: arrays.pop("actions"), r"data/demo_2 has no 'actions' dataset"),
        (
            lambda arrays: [arrays.pop(k) for k in list(arrays) if k.startswith("obs/")],
            r"data/demo_2 has no 'obs' group",
        ),
        (
            lambda arrays: arrays.pop("obs/object"),
            r"data/demo_2 differs from data/demo_0: obs keys agentview_image, robot0_eef_pos",
        ),
        (
            lambda arrays: arrays.update({"obs/object": np.zeros((3, 4))}),
            r"data/demo_2 differs from data/demo_0: obs/object holds floats of step shape \(4,\), "
            r"against floats of \(2,\)",
        ),
        (
            lambda arrays: arrays.update({"rewards": np.zeros(2)}),
            r"data/demo_2/rewards has shape \(2,\) for 3 actions",
        ),
    ],
    ids=["length", "no-actions", "no-obs", "keys", "shape", "rewards"],
)
def test_a_malformed_demo_is_refused_by_name(tmp_path: Path, edit, match: str) -> None:
    def alter(number: int, arrays: dict) -> None:
        if number == 2:
            edit(arrays)

    write_robomimic(tmp_path / "d.hdf5", edit=alter)
    assert_refused(tmp_path / "d.hdf5", tmp_path / "o.zarr", match + ".*nothing was written")


def test_existing_output_is_kept_without_force(source: Path, tmp_path: Path) -> None:
    dest = tmp_path / "out.zarr"
    dest.mkdir()
    (dest / "precious.txt").write_text("keep me")
    with pytest.raises(OutputExistsError, match="--force"):
        import_robomimic(source, dest)
    assert [p.name for p in dest.iterdir()] == ["precious.txt"]
    assert (dest / "precious.txt").read_text() == "keep me"
    import_robomimic(source, dest, force=True)
    assert EpisodeStore.open(dest).n_episodes == 4


def test_a_failure_leaves_the_replaced_output_untouched(tmp_path: Path) -> None:
    write_robomimic(tmp_path / "good.hdf5")
    import_robomimic(tmp_path / "good.hdf5", tmp_path / "out.zarr")
    before = EpisodeStore.open(tmp_path / "out.zarr").fingerprint()

    def edit(number: int, arrays: dict) -> None:
        if number == 10:
            arrays["actions"][0, 0] = np.inf

    write_robomimic(tmp_path / "bad.hdf5", edit=edit)
    with pytest.raises(DataError, match="data/demo_10/actions holds NaN or inf"):
        import_robomimic(tmp_path / "bad.hdf5", tmp_path / "out.zarr", force=True)
    assert EpisodeStore.open(tmp_path / "out.zarr").fingerprint() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.hdf5", "good.hdf5", "out.zarr"]


def test_the_cli_imports_and_refuses_in_one_line(cli, source: Path, tmp_path: Path) -> None:
    dest = tmp_path / "out.zarr"
    result = cli("data", "import", source, "--format", "robomimic", "--out", dest)
    assert result.code == 0, result.stderr
    assert "4 episodes, 18 steps" in result.stdout
    assert EpisodeStore.open(dest).n_episodes == 4
    train = tmp_path / "train.zarr"
    result = cli("data", "import", source, "--format", "robomimic", "--out", train,
                 "--filter", "train")  # fmt: skip
    assert result.code == 0, result.stderr
    assert EpisodeStore.open(train).meta("demo_index").tolist() == [0, 1, 10]
    result = cli("data", "import", source, "--format", "npz", "--out", tmp_path / "n",
                 "--filter", "train")  # fmt: skip
    assert result.code == 2 and "--filter applies to --format robomimic only" in result.stderr
    with h5py.File(tmp_path / "nodata.hdf5", "w") as f:
        f.create_group("mask")
    result = cli(
        "data", "import", tmp_path / "nodata.hdf5", "--format", "robomimic", "--out", tmp_path / "x"
    )
    assert result.code == 3
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1, result.stderr
    assert "no 'data' group" in result.stderr and "Traceback" not in result.stdout
    assert not (tmp_path / "x").exists()


def test_without_h5py_the_error_says_how_to_install_it(
    source: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vqbet_cli.errors import NotAvailableError

    monkeypatch.setitem(sys.modules, "h5py", None)  # `import h5py` now raises ImportError
    with pytest.raises(NotAvailableError, match="needs h5py: pip install h5py"):
        import_robomimic(source, tmp_path / "o.zarr")
    assert not (tmp_path / "o.zarr").exists()


def test_ctrl_c_midway_leaves_nothing(source: Path, tmp_path: Path) -> None:
    def interrupt(done: int, total: int) -> None:
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        import_robomimic(source, tmp_path / "o.zarr", progress=interrupt)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["low_dim.hdf5"]
