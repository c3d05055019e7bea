"""A data side packed beside a model: small, read back as the plot draws it, refused if changed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.errors import ArtifactError
from vqbet_cli.evaluate.datasets import DataSide
from vqbet_cli.evaluate.packed_data import (
    MAX_POINTS,
    OUTCOMES_FILE,
    TRAJECTORIES_FILE,
    decimated,
    pack_data_side,
    path_columns,
    read_packed_data_side,
)
from vqbet_cli.evaluate.plots import Trajectory

LABELS = ["clockwise", "counter-clockwise", None, "no turn", "clockwise", "counter-clockwise"]


def pusht_like_side(lengths=(40, 250, 12), dim: int = 20, seed: int = 0) -> DataSide:
    """Six episodes' labels, three of them drawn (one longer than MAX_POINTS), in PushT's
    20-number observations (world pixels)."""
    rng = np.random.default_rng(seed)
    drawn = [rng.uniform(0, 512, (n, dim)).astype(np.float32) for n in lengths]
    trajectories = [Trajectory(obs, LABELS[(3 * i) % len(LABELS)]) for i, obs in enumerate(drawn)]
    return DataSide("somewhere.zarr", "f" * 64, list(LABELS), trajectories)


def test_decimation_keeps_the_first_and_last_step_and_at_most_max_points() -> None:
    assert decimated(5).tolist() == [0, 1, 2, 3, 4]
    kept = decimated(1001)
    assert len(kept) <= MAX_POINTS and kept[0] == 0 and kept[-1] == 1000
    assert np.all(np.diff(kept) > 0)


def test_path_columns_are_what_each_scene_draws() -> None:
    assert path_columns("pusht", 20) == [18, 19]
    assert path_columns("pusht-image", 20) == [18, 19]  # the same scene
    assert path_columns("blockpush", 16) == [0, 1, 3, 4, 12, 13]
    assert path_columns("kitchen", 30) == [0, 1]  # no scene: the generic obs[0], obs[1]
    assert path_columns("pusht", 4) == [0, 1, 2, 3]  # not the scene's shape: all kept


def test_a_packed_side_reads_back_labels_and_drawn_trajectories(tmp_path: Path) -> None:
    side = pusht_like_side()
    pack_data_side(side, "pusht", "runs/data/pusht.zarr", tmp_path)
    assert {p.name for p in tmp_path.iterdir()} == {
        OUTCOMES_FILE,
        TRAJECTORIES_FILE,
        "manifest.json",
    }
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["kind"] == "data-side" and set(manifest["files"]) == {
        OUTCOMES_FILE,
        TRAJECTORIES_FILE,
    }
    assert (manifest["env"], manifest["fingerprint"]) == ("pusht", "f" * 64)
    packed, back = read_packed_data_side(tmp_path)
    assert (packed.env, packed.data, packed.episodes) == ("pusht", "runs/data/pusht.zarr", 6)
    assert back.labels == LABELS and back.fingerprint == "f" * 64
    assert back.path == str(tmp_path)
    assert [t.outcome for t in back.trajectories] == [t.outcome for t in side.trajectories]
    for original, restored in zip(side.trajectories, back.trajectories, strict=True):
        steps = decimated(len(original.obs))
        assert restored.obs.shape == (len(steps), 20) and len(restored.obs) <= MAX_POINTS
        np.testing.assert_array_equal(restored.obs[0], original.obs[0])  # every column
        np.testing.assert_array_equal(restored.obs[:, 18:], original.obs[steps, 18:])


def test_the_packed_file_is_small(tmp_path: Path) -> None:
    # 50 PushT demos of up to 300 steps: about 2 numbers a step, not 20.
    side = pusht_like_side(lengths=[300] * 50)
    side.labels = ["clockwise"] * 206
    pack_data_side(side, "pusht", None, tmp_path)
    assert (tmp_path / TRAJECTORIES_FILE).stat().st_size < 50 * MAX_POINTS * 2 * 4 + 10_000


@pytest.mark.parametrize(("env", "dim"), [("pusht", 20), ("blockpush", 16)])
def test_the_scene_draws_the_packed_trajectories_as_the_originals(
    env: str, dim: int, tmp_path: Path
) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from vqbet_cli.envs.registry import get_spec

    scale = 512.0 if env == "pusht" else 0.3
    side = pusht_like_side(lengths=(30, 150, 12), dim=dim)
    for t in side.trajectories:
        t.obs = (t.obs / 512.0 * scale).astype(np.float32)
    pack_data_side(side, env, None, tmp_path)
    _, back = read_packed_data_side(tmp_path)
    colors = {None: "#999999", "clockwise": "#0072b2", "counter-clockwise": "#d55e00"}
    colors["no turn"] = "#009e73"

    def drawn(trajectories: list[Trajectory]) -> bytes:
        fig = Figure(figsize=(3, 3), dpi=60)
        canvas = FigureCanvasAgg(fig)
        get_spec(env).scene.draw(fig.add_subplot(), trajectories, colors)
        canvas.draw()
        return bytes(canvas.buffer_rgba())

    assert drawn(back.trajectories) == drawn(side.trajectories)


def _flip_last_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("name", [OUTCOMES_FILE, TRAJECTORIES_FILE])
def test_a_changed_file_is_refused(name: str, tmp_path: Path) -> None:
    pack_data_side(pusht_like_side(), "pusht", None, tmp_path)
    _flip_last_byte(tmp_path / name)
    with pytest.raises(ArtifactError, match=f"{name} is corrupt or modified"):
        read_packed_data_side(tmp_path)
