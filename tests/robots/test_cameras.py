"""Camera frames resized to what a policy reads, and camera options checked."""

from __future__ import annotations

import numpy as np
import pytest

from vqbet_cli.errors import UsageError
from vqbet_cli.robots.cameras import CameraConfig, resized


def test_resizing_crops_to_the_aspect_and_averages_blocks() -> None:
    frame = np.zeros((4, 8, 3), dtype=np.uint8)
    frame[:, 2:4] = 100  # inside the centred 4x4 crop (columns 2..5)
    frame[:, 4:6] = 200
    frame[:, :2] = 255  # cut away by the crop
    out = resized(frame, (2, 2))
    assert out.shape == (2, 2, 3) and out.dtype == np.uint8
    assert out[:, 0].tolist() == [[100] * 3] * 2 and out[:, 1].tolist() == [[200] * 3] * 2


def test_resizing_to_the_same_size_changes_nothing() -> None:
    frame = np.random.default_rng(0).integers(0, 256, (6, 6, 3), dtype=np.uint8)
    np.testing.assert_array_equal(resized(frame, (6, 6)), frame)


def test_upsampling_repeats_pixels() -> None:
    frame = np.array([[[10, 20, 30], [40, 50, 60]]], dtype=np.uint8)  # 1 x 2
    out = resized(frame, (2, 4))
    assert out[:, :2].tolist() == [[[10, 20, 30]] * 2] * 2


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"kind": "kinect"}, "camera kind must be one of realsense, opencv"),
        ({"kind": "opencv", "size": [96]}, "camera size must be"),
        ({"kind": "realsense", "fps": 0}, "camera fps"),
    ],
)
def test_bad_camera_options_are_refused(options: dict, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        CameraConfig.from_options(options)
