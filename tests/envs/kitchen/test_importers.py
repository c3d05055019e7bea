from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.envs.kitchen.importers import import_bet_kitchen, import_d4rl, kitchen_state
from vqbet_cli.envs.registry import get_importer
from vqbet_cli.errors import DataError, NotAvailableError, OutputExistsError, UnknownNameError

# ----- sources in each layout ---------------------------------------------------------------


def _episodes(lengths: list[int], width: int, seed: int = 0) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [
        {
            "obs": rng.normal(size=(n, width)).astype(np.float32),
            "action": rng.uniform(-1, 1, size=(n, 9)).astype(np.float32),
        }
        for n in lengths
    ]


def write_bet_folder(
    folder: Path,
    episodes: list[dict[str, np.ndarray]],
    layout: str = "time-major",
    pad: float = 0.0,
) -> Path:
    """BeT's relay-kitchen arrays: padded to the longest episode, with an existence mask."""
    folder.mkdir(parents=True, exist_ok=True)
    steps = max(len(e["action"]) for e in episodes)
    width = episodes[0]["obs"].shape[1]
    obs = np.full((len(episodes), steps, width), pad, dtype=np.float32)
    actions = np.full((len(episodes), steps, 9), pad, dtype=np.float32)
    mask = np.zeros((len(episodes), steps), dtype=np.float32)
    for i, episode in enumerate(episodes):
        n = len(episode["action"])
        obs[i, :n], actions[i, :n], mask[i, :n] = episode["obs"], episode["action"], 1
    if layout == "time-major":
        obs, actions, mask = obs.swapaxes(0, 1), actions.swapaxes(0, 1), mask.T
    np.save(folder / "observations_seq.npy", obs)
    np.save(folder / "actions_seq.npy", actions)
    np.save(folder / "existence_mask.npy", mask)
    return folder


def write_d4rl_file(path: Path, episodes: list[dict[str, np.ndarray]]) -> Path:
    """The D4RL layout: flat arrays; episode 0 ends on a terminal, the others on timeouts."""
    h5py = pytest.importorskip("h5py")
    ends = np.cumsum([len(e["action"]) for e in episodes])
    terminals = np.zeros(ends[-1], dtype=bool)
    timeouts = np.zeros(ends[-1], dtype=bool)
    terminals[ends[0] - 1] = True
    timeouts[ends[1:-1] - 1] = True  # the last episode ends with the file
    with h5py.File(path, "w") as f:
        f["observations"] = np.concatenate([e["obs"] for e in episodes])
        f["actions"] = np.concatenate([e["action"] for e in episodes])
        f["rewards"] = np.zeros(ends[-1], dtype=np.float32)
        f["terminals"] = terminals
        f["timeouts"] = timeouts
    return path


def write_minari_file(path: Path, episodes: dict[int, dict[str, np.ndarray]]) -> Path:
    """Minari's FrankaKitchen layout: one group per episode, one observation more than actions."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        for number, episode in episodes.items():
            group = f.create_group(f"episode_{number}")
            n = len(episode["action"])
            group["actions"] = episode["action"]
            group["observations/observation"] = episode["obs"]
            group["observations/achieved_goal/microwave"] = np.zeros((n + 1, 1))
            group["observations/desired_goal/microwave"] = np.zeros((n + 1, 1))
            group["rewards"] = np.zeros(n)
            group["terminations"] = np.zeros(n, dtype=bool)
            group["truncations"] = np.zeros(n, dtype=bool)
    return path


def _check_kitchen_store(path: Path, expected: list[dict[str, np.ndarray]]) -> EpisodeStore:
    store = EpisodeStore.open(path)
    assert store.is_native and (store.env, store.fps) == ("kitchen", 12.5)
    assert (store.role("obs"), store.role("action")) == (["obs"], ["action"])
    assert store.keys == ["action", "obs"]
    assert store.lengths.tolist() == [len(e["action"]) for e in expected]
    for index, episode in enumerate(expected):
        got = store.episode(index)
        assert got["obs"].dtype == np.float32 and got["action"].dtype == np.float32
        np.testing.assert_array_equal(got["obs"], episode["obs"])
        np.testing.assert_array_equal(got["action"], episode["action"])
    assert validate_store(path) == []
    return store


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# ----- bet-kitchen --------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["time-major", "episode-major"])
@pytest.mark.parametrize("width", [60, 30])
def test_bet_kitchen_layouts_are_detected(tmp_path: Path, layout: str, width: int) -> None:
    # Lengths not sorted and an empty episode: only one axis order has prefix-of-ones masks.
    episodes = _episodes([5, 3, 0, 7, 2], width)
    src = write_bet_folder(tmp_path / "kitchen", episodes, layout, pad=np.nan)
    calls: list[tuple[int, int]] = []
    result = import_bet_kitchen(src, tmp_path / "out.zarr", progress=lambda *a: calls.append(a))
    kept = [e for e in episodes if len(e["action"])]
    expected = [{"obs": e["obs"][:, :30], "action": e["action"]} for e in kept]
    store = _check_kitchen_store(tmp_path / "out.zarr", expected)
    assert (result.episodes, result.steps, result.keys) == (4, 17, ["action", "obs"])
    source = store.attrs["source"]
    assert source["format"] == "bet-kitchen" and source["layout"] == layout
    assert source["skipped_empty_episodes"] == [2]
    assert calls == [(1, 4), (2, 4), (3, 4), (4, 4)]


def test_bet_kitchen_explicit_layout_settles_an_ambiguous_mask(tmp_path: Path) -> None:
    # Equal lengths: every mask is all ones, so both axis orders fit.
    episodes = _episodes([4, 4, 4], 60)
    src = write_bet_folder(tmp_path / "kitchen", episodes, "episode-major")
    before = _listing(tmp_path)
    with pytest.raises(DataError, match="fits both .* pass --layout time-major or"):
        import_bet_kitchen(src, tmp_path / "out.zarr")
    assert _listing(tmp_path) == before
    import_bet_kitchen(src, tmp_path / "out.zarr", layout="episode-major")
    expected = [{"obs": e["obs"][:, :30], "action": e["action"]} for e in episodes]
    store = _check_kitchen_store(tmp_path / "out.zarr", expected)
    assert store.attrs["source"]["layout"] == "episode-major"


def test_bet_kitchen_explicit_layout_that_does_not_fit(tmp_path: Path) -> None:
    src = write_bet_folder(tmp_path / "kitchen", _episodes([5, 3, 6], 60), "time-major")
    with pytest.raises(
        DataError, match="read episode-major, episode 3 lacks step 1 but has step 2"
    ):
        import_bet_kitchen(src, tmp_path / "out.zarr", layout="episode-major")
    with pytest.raises(DataError, match="layout must be one of auto, time-major, episode-major"):
        import_bet_kitchen(src, tmp_path / "out.zarr", layout="sideways")
    assert _listing(tmp_path) == _listing(src.parent) and not (tmp_path / "out.zarr").exists()


def _gap_in_mask(folder: Path) -> str:
    mask = np.load(folder / "existence_mask.npy")
    mask[1, 0] = 0  # time-major: episode 0 lacks step 1 but has step 2
    np.save(folder / "existence_mask.npy", mask)
    return "not a prefix of ones per episode in either layout .time-major: episode 0 lacks step 1"


def _mask_not_binary(folder: Path) -> str:
    mask = np.load(folder / "existence_mask.npy")
    mask[0, 0] = 0.5
    np.save(folder / "existence_mask.npy", mask)
    return "must hold only 0 and 1, holds 0.5"


def _fewer_actions(folder: Path) -> str:
    np.save(folder / "actions_seq.npy", np.load(folder / "actions_seq.npy")[:, :2])
    return r"shapes disagree: observations_seq \(6, 3, 60\), actions_seq \(6, 2, 9\)"


def _action_width(folder: Path) -> str:
    np.save(folder / "actions_seq.npy", np.load(folder / "actions_seq.npy")[..., :8])
    return "actions_seq.npy has 8 numbers per step, a kitchen action has 9"


def _obs_width(folder: Path) -> str:
    np.save(folder / "observations_seq.npy", np.load(folder / "observations_seq.npy")[..., :59])
    return "observations_seq.npy has 59 numbers per step"


def _flat_mask(folder: Path) -> str:
    np.save(folder / "existence_mask.npy", np.ones(18))
    return r"expected observations_seq \(T, N, D\)"


def _nan_action(folder: Path) -> str:
    actions = np.load(folder / "actions_seq.npy")
    actions[4, 2, 3] = np.nan  # time-major: episode 2, step 4
    np.save(folder / "actions_seq.npy", actions)
    return "actions_seq.npy holds NaN or inf in episode 2 at step 4; nothing was written"


def _inf_obs(folder: Path) -> str:
    obs = np.load(folder / "observations_seq.npy")
    obs[2, 0, 29] = np.inf
    np.save(folder / "observations_seq.npy", obs)
    return "observations_seq.npy holds NaN or inf in episode 0 at step 2"


def _no_steps(folder: Path) -> str:
    np.save(folder / "existence_mask.npy", np.zeros((6, 3)))
    return "no episode has any step"


def _pickled(folder: Path) -> str:
    np.save(folder / "actions_seq.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    return "actions_seq.npy: cannot read as .npy"


BAD_BET = {
    "gap in mask": _gap_in_mask,
    "mask not 0/1": _mask_not_binary,
    "shape mismatch": _fewer_actions,
    "action width": _action_width,
    "observation width": _obs_width,
    "mask not 2-D": _flat_mask,
    "NaN action": _nan_action,
    "inf observation": _inf_obs,
    "no steps": _no_steps,
    "pickled array": _pickled,
}


@pytest.mark.parametrize("bad", sorted(BAD_BET))
def test_bad_bet_folders_write_nothing(tmp_path: Path, bad: str) -> None:
    src = write_bet_folder(tmp_path / "kitchen", _episodes([5, 3, 6], 60), "time-major")
    message = BAD_BET[bad](src)
    before = _listing(tmp_path)
    with pytest.raises(DataError, match=message):
        import_bet_kitchen(src, tmp_path / "out.zarr")
    assert _listing(tmp_path) == before


@pytest.mark.parametrize("name", ["observations_seq.npy", "actions_seq.npy", "existence_mask.npy"])
def test_bet_kitchen_missing_file(tmp_path: Path, name: str) -> None:
    src = write_bet_folder(tmp_path / "kitchen", _episodes([5, 3], 60))
    (src / name).unlink()
    with pytest.raises(DataError, match=f"no {name} .a bet-kitchen folder holds"):
        import_bet_kitchen(src, tmp_path / "out.zarr")
    with pytest.raises(DataError, match="no such folder"):
        import_bet_kitchen(tmp_path / "elsewhere", tmp_path / "out.zarr")
    assert not (tmp_path / "out.zarr").exists()


def test_bet_kitchen_nan_in_padding_is_ignored(tmp_path: Path) -> None:
    episodes = _episodes([2, 5], 60)
    src = write_bet_folder(tmp_path / "kitchen", episodes, pad=np.nan)
    assert import_bet_kitchen(src, tmp_path / "out.zarr").steps == 7
    assert validate_store(tmp_path / "out.zarr") == []


def test_bet_kitchen_existing_output_needs_force(tmp_path: Path) -> None:
    src = write_bet_folder(tmp_path / "kitchen", _episodes([5, 3, 6], 60))
    dest = tmp_path / "out.zarr"
    dest.mkdir()
    (dest / "precious.txt").write_text("keep me")
    with pytest.raises(OutputExistsError, match="--force"):
        import_bet_kitchen(src, dest)
    assert (dest / "precious.txt").read_text() == "keep me"
    assert import_bet_kitchen(src, dest, force=True).episodes == 3
    assert not (dest / "precious.txt").exists()


# ----- d4rl: the D4RL and Minari layouts ------------------------------------------------------


def test_kitchen_state_mappings() -> None:
    d4rl = np.arange(2 * 60, dtype=np.float64).reshape(2, 60)
    np.testing.assert_array_equal(kitchen_state(d4rl), d4rl[:, :30].astype(np.float32))
    gym = np.arange(2 * 59, dtype=np.float64).reshape(2, 59)
    state = kitchen_state(gym)
    assert state.shape == (2, 30) and state.dtype == np.float32
    np.testing.assert_array_equal(state[:, :9], gym[:, 0:9])  # robot joint positions
    np.testing.assert_array_equal(state[:, 9:], gym[:, 18:39])  # object positions


def test_d4rl_layout(tmp_path: Path) -> None:
    episodes = _episodes([4, 6, 5, 3], 60)
    src = write_d4rl_file(tmp_path / "kitchen-mixed-v0.hdf5", episodes)
    calls: list[tuple[int, int]] = []
    result = import_d4rl(src, tmp_path / "out.zarr", progress=lambda *a: calls.append(a))
    expected = [{"obs": e["obs"][:, :30], "action": e["action"]} for e in episodes]
    store = _check_kitchen_store(tmp_path / "out.zarr", expected)
    assert (result.episodes, result.steps) == (4, 18)
    assert store.attrs["source"]["format"] == "d4rl"
    assert store.attrs["source"]["layout"] == "d4rl"
    assert calls[-1] == (4, 4)


def test_d4rl_terminal_and_timeout_on_the_same_step(tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    episodes = _episodes([3, 4], 60)
    src = write_d4rl_file(tmp_path / "k.hdf5", episodes)
    with h5py.File(src, "a") as f:
        f["timeouts"][2] = True  # episode 0 ends on both flags
        f["terminals"][6] = True  # so does the last episode, at the last step
    assert EpisodeStore.open(import_d4rl(src, tmp_path / "o.zarr").path).lengths.tolist() == [3, 4]


def test_minari_layout(tmp_path: Path) -> None:
    # Episode numbers sort as numbers (2 before 10); the last observation of each is dropped.
    episodes = dict(zip([0, 1, 2, 10], _episodes([5, 3, 7, 4], 59), strict=True))
    rng = np.random.default_rng(1)
    for episode in episodes.values():
        episode["obs"] = np.concatenate([episode["obs"], rng.normal(size=(1, 59))]).astype(
            np.float32
        )
    src = write_minari_file(tmp_path / "main_data.hdf5", episodes)
    result = import_d4rl(src, tmp_path / "out.zarr")
    expected = [
        {
            "obs": np.concatenate([e["obs"][:-1, 0:9], e["obs"][:-1, 18:39]], axis=1),
            "action": e["action"],
        }
        for e in episodes.values()
    ]
    store = _check_kitchen_store(tmp_path / "out.zarr", expected)
    assert (result.episodes, result.steps) == (4, 19)
    assert store.attrs["source"]["layout"] == "minari"


def _d4rl_fewer_actions(tmp_path: Path) -> tuple[Path, str]:
    h5py = pytest.importorskip("h5py")
    src = write_d4rl_file(tmp_path / "k.hdf5", _episodes([4, 5], 60))
    with h5py.File(src, "a") as f:
        actions = f["actions"][:-1]
        del f["actions"]
        f["actions"] = actions
    return src, r"/actions has shape \(8, 9\), /observations has 9 steps"


def _d4rl_nan(tmp_path: Path) -> tuple[Path, str]:
    h5py = pytest.importorskip("h5py")
    src = write_d4rl_file(tmp_path / "k.hdf5", _episodes([4, 5], 60))
    with h5py.File(src, "a") as f:
        f["observations"][6, 12] = np.nan
    return src, "observations holds NaN or inf in episode 1 at step 2; nothing was written"


def _d4rl_no_flags(tmp_path: Path) -> tuple[Path, str]:
    h5py = pytest.importorskip("h5py")
    src = write_d4rl_file(tmp_path / "k.hdf5", _episodes([4, 5], 60))
    with h5py.File(src, "a") as f:
        del f["terminals"], f["timeouts"]
    return src, "needs 'terminals' or 'timeouts'"


def _d4rl_obs_width(tmp_path: Path) -> tuple[Path, str]:
    return write_d4rl_file(tmp_path / "k.hdf5", _episodes([4, 5], 17)), "has 17 numbers per step"


def _minari_observation_count(tmp_path: Path) -> tuple[Path, str]:
    episodes = {0: _episodes([4], 59)[0]}  # as many observations as actions: one too few
    src = write_minari_file(tmp_path / "m.hdf5", episodes)
    return src, "episode_0/observations/observation has 4 steps for 4 actions"


def _minari_nan(tmp_path: Path) -> tuple[Path, str]:
    episodes = dict(enumerate(_episodes([3, 6], 59)))
    for episode in episodes.values():
        episode["obs"] = np.concatenate([episode["obs"], episode["obs"][-1:]])
    episodes[1]["action"][2, 0] = np.nan
    src = write_minari_file(tmp_path / "m.hdf5", episodes)
    return src, "actions holds NaN or inf in episode 1 at step 2"


def _neither_layout(tmp_path: Path) -> tuple[Path, str]:
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "other.hdf5", "w") as f:
        f["data"] = np.zeros(3)
    return tmp_path / "other.hdf5", "neither the D4RL layout .* nor the Minari layout"


def _not_hdf5(tmp_path: Path) -> tuple[Path, str]:
    pytest.importorskip("h5py")
    (tmp_path / "k.hdf5").write_text("not an HDF5 file")
    return tmp_path / "k.hdf5", "cannot read as HDF5"


def _missing_file(tmp_path: Path) -> tuple[Path, str]:
    pytest.importorskip("h5py")
    return tmp_path / "nothing.hdf5", "nothing.hdf5: no such file"


BAD_HDF5 = {
    "shape mismatch": _d4rl_fewer_actions,
    "NaN observation": _d4rl_nan,
    "no episode flags": _d4rl_no_flags,
    "observation width": _d4rl_obs_width,
    "Minari observation count": _minari_observation_count,
    "Minari NaN action": _minari_nan,
    "neither layout": _neither_layout,
    "not HDF5": _not_hdf5,
    "missing file": _missing_file,
}


@pytest.mark.parametrize("bad", sorted(BAD_HDF5))
def test_bad_hdf5_files_write_nothing(tmp_path: Path, bad: str) -> None:
    src, message = BAD_HDF5[bad](tmp_path)
    before = _listing(tmp_path)
    with pytest.raises(DataError, match=message):
        import_d4rl(src, tmp_path / "out.zarr")
    assert _listing(tmp_path) == before


def test_d4rl_existing_output_needs_force(tmp_path: Path) -> None:
    src = write_d4rl_file(tmp_path / "k.hdf5", _episodes([4, 5], 60))
    dest = tmp_path / "out.zarr"
    dest.mkdir()
    (dest / "precious.txt").write_text("keep me")
    with pytest.raises(OutputExistsError, match="--force"):
        import_d4rl(src, dest)
    assert (dest / "precious.txt").read_text() == "keep me"
    assert import_d4rl(src, dest, force=True).episodes == 2


def test_d4rl_without_h5py_names_the_package(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "h5py", None)  # `import h5py` raises ImportError
    with pytest.raises(NotAvailableError, match="pip install h5py"):
        import_d4rl(tmp_path / "k.hdf5", tmp_path / "out.zarr")
    assert not (tmp_path / "out.zarr").exists()


def test_kitchen_formats_are_registered() -> None:
    assert get_importer("bet-kitchen") is import_bet_kitchen
    assert get_importer("d4rl") is import_d4rl
    known = "bet-kitchen, d4rl, diffusion-policy, gpt-driver, lerobot, npz, robomimic"
    with pytest.raises(UnknownNameError, match=known):
        get_importer("hdf5")


# ----- the command line ----------------------------------------------------------------------


def test_cli_imports_both_formats(cli, tmp_path: Path) -> None:
    src = write_bet_folder(tmp_path / "kitchen", _episodes([5, 0, 3, 6], 60))
    dest = tmp_path / "kitchen.zarr"
    result = cli("data", "import", src, "--format", "bet-kitchen", "--out", dest)
    assert result.code == 0, result.stderr
    assert "3 episodes, 14 steps, keys action, obs" in result.stdout
    assert cli("data", "validate", dest).code == 0

    result = cli("data", "import", src, "--format", "bet-kitchen", "--out", dest)
    assert result.code == 5 and "--force" in result.stderr

    np.save(src / "existence_mask.npy", np.ones((6, 4)) - np.eye(6, 4))
    result = cli("data", "import", src, "--format", "bet-kitchen", "--out", tmp_path / "b.zarr")
    assert result.code == 3 and result.stderr.startswith("error: ")
    assert result.stderr.count("\n") == 1 and "prefix of ones" in result.stderr
    assert not (tmp_path / "b.zarr").exists()

    pytest.importorskip("h5py")
    hdf5 = write_d4rl_file(tmp_path / "kitchen.hdf5", _episodes([4, 6], 60))
    result = cli("data", "import", hdf5, "--format", "d4rl", "--out", dest, "--force")
    assert result.code == 0, result.stderr
    assert "2 episodes, 10 steps" in result.stdout


def test_cli_layout_option(cli, tmp_path: Path) -> None:
    # Equal lengths: the mask fits both layouts, and --layout settles it.
    src = write_bet_folder(tmp_path / "kitchen", _episodes([4, 4], 30))
    dest = tmp_path / "k.zarr"
    ambiguous = cli("data", "import", src, "--format", "bet-kitchen", "--out", dest)
    assert ambiguous.code == 3 and "--layout" in ambiguous.stderr
    settled = cli(
        "data", "import", src, "--format", "bet-kitchen", "--out", dest, "--layout", "time-major"
    )
    assert settled.code == 0, settled.stderr
    wrong = cli("data", "import", src, "--format", "npz", "--out", dest, "--layout", "auto")
    assert wrong.code == 2 and "bet-kitchen only" in wrong.stderr
