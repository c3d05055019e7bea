"""Two cameras through every command (train, eval, rollout, deploy on the simulated robot),
and the camera data each command refuses in one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.camera_data import TINY_CAMERA_CONFIG, make_camera_store
from vqbet_cli.data.store import EpisodeStore, open_zarr_group

TRAIN = ["--cameras", "img,wrist", "--state", "agent_pos", "--device", "cpu"]


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A VQ-BeT run over two cameras and the agent position, trained 300 steps by the CLI."""
    from vqbet_cli.cli.app import run

    root = tmp_path_factory.mktemp("cameras")
    store = make_camera_store(root / "cam.zarr", env="pusht-2cam")
    (root / "tiny.yaml").write_text(TINY_CAMERA_CONFIG)
    code = run(
        [
            "train",
            "--data",
            str(store),
            "--run",
            str(root / "run"),
            "--config",
            str(root / "tiny.yaml"),
        ]
        + TRAIN
    )
    assert code == 0
    return root / "run"


def test_a_two_camera_run_records_its_observation_spec(camera_run: Path) -> None:
    spec = yaml.safe_load((camera_run / "policy" / "config.yaml").read_text())
    assert spec["env"] == "pusht-2cam"
    assert spec["observation"]["cameras"] == ["img", "wrist"]
    assert spec["observation"]["state"] == ["agent_pos"]
    assert spec["parts"] == {"img": [96, 96, 3], "wrist": [96, 96, 3], "agent_pos": [2]}
    assert spec["observation"]["encoder"]["image_size"] == [96, 96]
    manifest = json.loads((camera_run / "policy" / "manifest.json").read_text())
    assert manifest["observation"] == spec["parts"]
    metrics = json.loads((camera_run / "policy" / "metrics.json").read_text())
    assert metrics["training"]["steps"] == 300


@pytest.mark.slow  # about 16 s
def test_a_two_camera_policy_evaluates_rolls_out_and_deploys(
    cli, camera_run: Path, tmp_path: Path
) -> None:
    result = cli("eval", "--run", camera_run, "--episodes", "2")
    assert result.code == 0, result.stderr
    (folder,) = (camera_run / "eval").glob("pusht-2cam-seed100000-n2-*")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["env"] == "pusht-2cam" and metrics["episodes"] == 2
    assert (folder / "trajectories.png").exists()

    out = tmp_path / "rollouts.zarr"
    result = cli("rollout", "--run", camera_run, "--episodes", "1", "--out", out)
    assert result.code == 0, result.stderr
    assert EpisodeStore.open(out).n_episodes == 1

    rec = tmp_path / "rec.zarr"
    result = cli(
        "deploy",
        "--robot",
        "sim:pusht-2cam",
        "--policy",
        camera_run,
        "--episodes",
        "1",
        "--max-steps",
        "6",
        "--hz",
        "100",
        "--watchdog",
        "30",
        "--yes",
        "--record",
        rec,
    )
    assert result.code == 0, result.stderr
    recording = EpisodeStore.open(rec)
    assert {"img", "wrist", "agent_pos", "obs", "action"} <= set(recording.keys)
    assert {"img", "wrist"} <= set(recording.role("image"))
    frames = recording.read("wrist")
    assert frames.dtype == np.uint8 and frames.shape == (6, 96, 96, 3)


def test_a_policy_is_refused_by_an_env_without_its_camera(
    cli, camera_run: Path, tmp_path: Path
) -> None:
    before = sorted((camera_run / "eval").glob("*")) if (camera_run / "eval").exists() else []
    result = cli("eval", "--run", camera_run, "--env", "pusht-image", "--episodes", "1")
    assert result.code != 0
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert "wrist" in result.stderr and "missing" in result.stderr
    after = sorted((camera_run / "eval").glob("*")) if (camera_run / "eval").exists() else []
    assert after == before


@pytest.fixture
def camera_store(tmp_path: Path) -> Path:
    return make_camera_store(tmp_path / "cam.zarr", env="pusht-image", episodes=2, steps=8)


def _cut_images(store: Path, steps: int) -> None:
    """Make data/img shorter than the episodes, as a truncated copy leaves it."""
    group = open_zarr_group(store, mode="r+")
    group["data/img"].resize((steps, 96, 96, 3))


def _float_images(store: Path) -> None:
    group = open_zarr_group(store, mode="r+")
    images = group["data/img"][:]
    del group["data/img"]
    group.create_array("data/img", data=images.astype(np.float32), chunks=(4, 96, 96, 3))


@pytest.mark.parametrize(
    ("spoil", "options", "message"),
    [
        (None, ["--cameras", "front"], "no camera key 'front'"),
        (None, ["--cameras", "img", "--state", "velocity"], "no state key 'velocity'"),
        (_float_images, ["--cameras", "img"], "not a camera's frames: float32"),
        (lambda s: _cut_images(s, 10), ["--cameras", "img"], "data/img has 10 steps"),
    ],
)
def test_camera_data_that_cannot_train_is_refused_before_anything_is_written(
    cli, camera_store: Path, tmp_path: Path, spoil, options, message
) -> None:  # type: ignore[no-untyped-def]
    if spoil is not None:
        spoil(camera_store)
    (tmp_path / "tiny.yaml").write_text(TINY_CAMERA_CONFIG)
    run = tmp_path / "run"
    result = cli(
        "train",
        "--data",
        camera_store,
        "--run",
        run,
        "--config",
        tmp_path / "tiny.yaml",
        *options,
    )
    assert result.code != 0
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert message in result.stderr
    assert not run.exists()


def test_validate_finds_an_image_array_shorter_than_the_actions(cli, camera_store: Path) -> None:
    _cut_images(camera_store, 10)
    result = cli("data", "validate", camera_store)
    assert result.code != 0
    assert "img" in result.stderr + result.stdout


@pytest.mark.slow
def test_benchmark_times_the_encoder_pass_beside_the_gpt(cli, camera_run: Path) -> None:
    result = cli("benchmark", "--policy", camera_run, "--methods", "vqbet,bc", "--json")
    assert result.code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["shapes"]["cameras"] == ["img", "wrist"]
    vq = report["methods"]["vqbet"]
    assert vq["encoder_ms_p50"] > 0 and vq["gpt_forward_ms_p50"] > 0
    assert vq["latency_ms_p50"] >= vq["encoder_ms_p50"]
    assert report["methods"]["bc"]["train_samples_per_s"] > 0


def test_a_camera_policy_exports_to_a_zoo_folder_that_acts(
    cli, camera_run: Path, tmp_path: Path
) -> None:
    import vqbet_cli

    out = tmp_path / "zoo-cam"
    result = cli("zoo", "add", camera_run, "--out", out, "--name", "cam")
    assert result.code == 0, result.stderr
    policy = vqbet_cli.load_policy(out)
    assert policy.encoder is not None and policy.encoder.cameras == ("img", "wrist")
    from vqbet_cli.envs.registry import make_env

    env = make_env("pusht-2cam")
    obs, _ = env.reset(seed=3)
    assert policy.act(obs).shape == (2,)
