from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import synthetic_pusht_arrays, write_dp_store


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
    }


def _assert_clean_failure(result, code: int | None = None) -> None:
    assert result.code != 0 if code is None else result.code == code
    assert result.stderr.startswith("error: ")
    assert result.stderr.count("\n") == 1, result.stderr
    assert "Traceback" not in result.stderr + result.stdout


# ----- bad inputs: one line on stderr, a non-zero exit code, nothing written ---------------


def _missing(tmp: Path) -> Path:
    return tmp / "nothing-here.zarr"


def _not_zarr(tmp: Path) -> Path:
    (tmp / "plain").mkdir()
    (tmp / "plain" / "notes.txt").write_text("not a store")
    return tmp / "plain"


def _ends_disagree(tmp: Path) -> Path:
    arrays, _ = synthetic_pusht_arrays([10, 10])
    return write_dp_store(tmp / "ends.zarr", arrays, np.array([10, 25]))


def _truncated_chunk(tmp: Path) -> Path:
    arrays, ends = synthetic_pusht_arrays([10, 10])
    path = write_dp_store(tmp / "trunc.zarr", arrays, ends, chunk_rows=8)
    chunk = path / "data" / "action" / "1.0"
    chunk.write_bytes(chunk.read_bytes()[:12])
    return path


def _corrupt_chunk(tmp: Path) -> Path:
    arrays, ends = synthetic_pusht_arrays([10, 10])
    path = write_dp_store(tmp / "corrupt.zarr", arrays, ends, chunk_rows=8)
    chunk = path / "data" / "state" / "0.0"
    chunk.write_bytes(bytes(range(256)) * 4)
    return path


def _nan_action(tmp: Path) -> Path:
    arrays, ends = synthetic_pusht_arrays([10, 10])
    arrays["action"][13, 1] = np.nan
    return write_dp_store(tmp / "nan.zarr", arrays, ends)


BAD_STORES = {
    "missing path": (_missing, "no such file or directory"),
    "directory that is not Zarr": (_not_zarr, "not a Zarr store"),
    "episode_ends disagree": (_ends_disagree, "ends at 25"),
    "truncated chunk": (_truncated_chunk, "cannot decode the chunk holding steps 8..15"),
    "corrupt chunk": (_corrupt_chunk, "cannot decode the chunk holding steps 0..7"),
}
COMMANDS = {
    "inspect": lambda src, tmp: ["data", "inspect", src],
    "replay": lambda src, tmp: ["data", "replay", src, "--env", "pusht"],
    "import": lambda src, tmp: [
        "data",
        "import",
        src,
        "--format",
        "diffusion-policy",
        "--out",
        tmp / "out.zarr",
    ],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("bad", sorted(BAD_STORES))
def test_bad_stores_fail_cleanly_and_write_nothing(
    cli, tmp_path: Path, bad: str, command: str
) -> None:
    make, message = BAD_STORES[bad]
    source = make(tmp_path)
    before = _snapshot(tmp_path)
    result = cli(*COMMANDS[command](source, tmp_path))
    _assert_clean_failure(result, code=3)
    assert message in result.stderr
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("bad", sorted(BAD_STORES))
def test_validate_reports_bad_stores(cli, tmp_path: Path, bad: str) -> None:
    make, message = BAD_STORES[bad]
    source = make(tmp_path)
    before = _snapshot(tmp_path)
    result = cli("data", "validate", source)
    _assert_clean_failure(result, code=3)
    assert _snapshot(tmp_path) == before


def test_nan_in_an_action(cli, tmp_path: Path) -> None:
    source = _nan_action(tmp_path)
    before = _snapshot(tmp_path)
    result = cli("data", "validate", source)
    _assert_clean_failure(result, code=3)
    assert "data/action: NaN or inf in 1 step(s), first at step 13" in result.stdout
    for args in (
        ["data", "replay", source, "--env", "pusht"],
        ["data", "import", source, "--format", "diffusion-policy", "--out", tmp_path / "out.zarr"],
    ):
        result = cli(*args)
        _assert_clean_failure(result, code=3)
        assert "NaN or inf" in result.stderr
    assert _snapshot(tmp_path) == before


def test_unknown_env_name(cli, dp_store: Path) -> None:
    result = cli("data", "replay", dp_store, "--env", "pushq")
    _assert_clean_failure(result, code=2)
    from vqbet_cli.envs.registry import env_names

    assert "pusht" in env_names() and "blockpush" in env_names()
    assert f"unknown environment 'pushq' (known: {', '.join(env_names())})" in result.stderr


def test_unknown_format_and_dataset(cli, dp_store: Path, tmp_path: Path) -> None:
    result = cli("data", "import", dp_store, "--format", "hdf5", "--out", tmp_path / "o.zarr")
    _assert_clean_failure(result, code=2)
    result = cli("data", "download", "kitchen-human", "--out", tmp_path)
    _assert_clean_failure(result, code=2)
    assert "unknown dataset 'kitchen-human'" in result.stderr
    assert not (tmp_path / "o.zarr").exists()


def test_existing_output_needs_force(cli, dp_store: Path, tmp_path: Path) -> None:
    dest = tmp_path / "out.zarr"
    assert cli("data", "import", dp_store, "--format", "diffusion-policy", "--out", dest).code == 0
    before = _snapshot(tmp_path)
    result = cli("data", "import", dp_store, "--format", "diffusion-policy", "--out", dest)
    _assert_clean_failure(result, code=5)
    assert "--force" in result.stderr
    assert _snapshot(tmp_path) == before
    assert (
        cli(
            "data", "import", dp_store, "--format", "diffusion-policy", "--out", dest, "--force"
        ).code
        == 0
    )
    (tmp_path / "dl" / "pusht_cchi_v7_replay.zarr").mkdir(parents=True)
    result = cli(
        "data",
        "download",
        "pusht",
        "--out",
        tmp_path / "dl",
        "--url",
        "http://127.0.0.1:9/never-contacted.zip",
    )
    _assert_clean_failure(result, code=5)


# ----- the real demos ----------------------------------------------------------------------


def test_inspect_json_on_real_subset(cli, pusht_subset: Path) -> None:
    result = cli("data", "inspect", pusht_subset, "--json")
    assert result.code == 0
    report = json.loads(result.stdout)
    assert report["episodes"] == 6
    assert report["keys"]["keypoint"]["shape"] == [9, 2]
    assert report["keys"]["action"]["dtype"] == "float32"
    assert set(report["keys"]["action"]) >= {"min", "max", "mean", "std"}


@pytest.mark.slow  # 10 to 30 s on a 2-core CPU
def test_inspect_real_demos_counts(cli, pusht_zarr: Path) -> None:
    result = cli("data", "inspect", pusht_zarr, "--json")
    assert result.code == 0
    report = json.loads(result.stdout)
    assert (report["episodes"], report["steps"]) == (206, 25650)
    assert report["length"] == {"min": 49, "mean": pytest.approx(124.51, abs=0.01), "max": 246}
    assert report["keys"]["img"]["shape"] == [96, 96, 3]


def test_inspect_table(cli, pusht_subset: Path) -> None:
    result = cli("data", "inspect", pusht_subset)
    assert result.code == 0
    assert "6 episodes" in result.stdout and "keypoint" in result.stdout


def test_validate_ok(cli, pusht_subset: Path) -> None:
    result = cli("data", "validate", pusht_subset)
    assert result.code == 0 and "valid (6 episodes" in result.stdout


def test_import_then_replay_the_imported_store(cli, pusht_subset: Path, tmp_path: Path) -> None:
    dest = tmp_path / "pusht.zarr"
    result = cli("data", "import", pusht_subset, "--format", "diffusion-policy", "--out", dest)
    assert result.code == 0 and "6 episodes" in result.stdout
    direct = json.loads(cli("data", "replay", pusht_subset, "--env", "pusht", "--json").stdout)
    imported = json.loads(cli("data", "replay", dest, "--env", "pusht", "--json").stdout)
    assert imported == direct
    assert imported["episodes"] == 6 and imported["median_block_err_px"] < 0.01


def test_replay_table(cli, pusht_subset: Path) -> None:
    result = cli("data", "replay", pusht_subset, "--env", "pusht")
    assert result.code == 0 and "median final coverage" in result.stdout


def test_npz_import_from_the_command_line(cli, tmp_path: Path) -> None:
    np.savez(
        tmp_path / "d.npz",
        obs=np.zeros((6, 2)),
        action=np.ones((6, 1)),
        episode_ends=np.array([2, 6]),
    )
    result = cli(
        "data",
        "import",
        tmp_path / "d.npz",
        "--format",
        "npz",
        "--out",
        tmp_path / "d.zarr",
        "--env",
        "toy",
        "--fps",
        "5",
    )
    assert result.code == 0
    report = json.loads(cli("data", "inspect", tmp_path / "d.zarr", "--json").stdout)
    assert (report["env"], report["fps"], report["episodes"]) == ("toy", 5.0, 2)
    assert report["keys"]["obs"]["role"] == "obs"


def test_ctrl_c_during_import_writes_nothing(
    cli, dp_store: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vqbet_cli.data import store as store_module

    def interrupted(self, data, meta=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(store_module.EpisodeStore, "append_episode", interrupted)
    before = _snapshot(tmp_path)
    result = cli(
        "data", "import", dp_store, "--format", "diffusion-policy", "--out", tmp_path / "out.zarr"
    )
    assert result.code == 130 and result.stderr.startswith("error: interrupted")
    assert _snapshot(tmp_path) == before
