"""Tests for the numpy PushT rasterizer, including a check against the recorded demo frames."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.envs.pusht.geometry import WORLD_SIZE
from vqbet_cli.envs.pusht.render import (
    AGENT_FILL_COLOR,
    BLOCK_FILL_COLOR,
    GOAL_COLOR,
    render_pusht,
)

# The Diffusion Policy demos live next to the checkout (../shared), as in the CLI examples.
DEMO_STORE = Path(
    os.environ.get(
        "VQBET_PUSHT_ZARR",
        Path(__file__).resolve().parents[4] / "shared/data/pusht/pusht_cchi_v7_replay.zarr",
    )
)

# Mean abs difference (0..255 scale, over all pixels and channels) vs the recorded 96x96
# frames, 50 frames spread evenly over the store. Measured 0.62 (0.61 over 200 frames); what
# is left is edge softness: the demos were drawn aliased with pygame at 512 and shrunk
# bilinearly, while we box-filter. Flat colours at exact positions measured 1.77, so this
# bound (1.5x measured) also catches losing the rim style or the half-unit offset.
DEMO_MAX_MEAN_ABS_DIFF = 0.93

AGENT = (120.0, 400.0)
BLOCK = (300.0, 150.0, 0.4)


def _pixel(size: int, x: float, y: float) -> tuple[int, int]:
    """Image (row, col) holding world point (x, y): y runs down the rows."""
    s = size / WORLD_SIZE
    return int(y * s), int(x * s)


def _t_centroid(pose: tuple[float, float, float]) -> tuple[float, float]:
    # Area-weighted centroid of bar (3600 at y=15) and stem (2700 at y=75): local (0, 40.7),
    # inside the stem and clear of the rim lines.
    local_y = (3600 * 15 + 2700 * 75) / 6300
    x, y, angle = pose
    return x - math.sin(angle) * local_y, y + math.cos(angle) * local_y


def test_shape_and_dtype() -> None:
    img = render_pusht(AGENT, BLOCK)
    assert img.shape == (96, 96, 3)
    assert img.dtype == np.uint8


@pytest.mark.parametrize("size", [96, 512])
def test_colours_where_expected(size: int) -> None:
    img = render_pusht(AGENT, BLOCK, size=size).astype(int)
    agent = img[_pixel(size, *AGENT)]
    assert agent[2] > 200 and agent[0] < 110, agent  # RoyalBlue family
    np.testing.assert_allclose(agent, AGENT_FILL_COLOR, atol=3)
    np.testing.assert_array_equal(img[_pixel(size, 40.0, 470.0)], (255, 255, 255))
    np.testing.assert_allclose(img[_pixel(size, *_t_centroid(BLOCK))], BLOCK_FILL_COLOR, atol=3)
    goal = _t_centroid((256.0, 256.0, math.pi / 4))
    np.testing.assert_allclose(img[_pixel(size, *goal)], GOAL_COLOR, atol=3)


def test_y_points_down() -> None:
    # An agent near the top of the world lands in the top rows, not the bottom ones.
    img = render_pusht((256.0, 60.0), BLOCK)
    assert img[_pixel(96, 256.0, 60.0)][2] > 200
    assert tuple(img[_pixel(96, 256.0, 452.0)]) == (255, 255, 255)


def test_deterministic_and_input_not_modified() -> None:
    agent = np.array(AGENT)
    block = np.array(BLOCK)
    first = render_pusht(agent, block)
    np.testing.assert_array_equal(first, render_pusht(agent, block))
    np.testing.assert_array_equal(agent, AGENT)
    np.testing.assert_array_equal(block, BLOCK)


def test_supersampling_only_softens_edges() -> None:
    hard = render_pusht(AGENT, BLOCK, supersample=1).astype(int)
    soft = render_pusht(AGENT, BLOCK, supersample=4).astype(int)
    # Anti-aliasing adds in-between shades but leaves most of the image as it was.
    assert len(np.unique(soft.reshape(-1, 3), axis=0)) > len(np.unique(hard.reshape(-1, 3), axis=0))
    assert np.mean(np.abs(hard - soft)) < 3.0


def test_shapes_partly_outside_the_world() -> None:
    img = render_pusht((-5.0, 520.0), (-30.0, 500.0, 2.0), size=64)
    assert img.shape == (64, 64, 3)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        render_pusht(AGENT, BLOCK, size=0)
    with pytest.raises(ValueError):
        render_pusht(AGENT, BLOCK[:2])


def test_matches_recorded_demo_frames() -> None:
    if not DEMO_STORE.is_dir():
        pytest.skip(f"PushT demo store not found at {DEMO_STORE} (set VQBET_PUSHT_ZARR)")
    zarr = pytest.importorskip("zarr")
    group = zarr.open_group(str(DEMO_STORE), mode="r")
    states, frames = group["data/state"], group["data/img"]
    idx = np.linspace(0, states.shape[0] - 1, 50).astype(int)
    states = states.get_orthogonal_selection((idx,))
    frames = frames.get_orthogonal_selection((idx,))
    diffs = [
        np.abs(render_pusht(s[:2], s[2:5]).astype(np.float32) - frame).mean()
        for s, frame in zip(states, frames, strict=True)
    ]
    assert float(np.mean(diffs)) < DEMO_MAX_MEAN_ABS_DIFF, diffs
