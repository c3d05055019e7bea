"""Rollout videos: overlays, GIF and MP4 files, refusals, and atomic replacement."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vqbet_cli.errors import NotAvailableError, UsageError
from vqbet_cli.evaluate import video
from vqbet_cli.evaluate.video import annotate_frame, write_video


def make_frames(n: int, height: int = 30, width: int = 40, seed: int = 0) -> list[np.ndarray]:
    """Distinct frames (a GIF writer may merge identical neighbours)."""
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, size=(height, width, 3), dtype=np.uint8) for _ in range(n)]


def test_annotate_frame_draws_top_left_only() -> None:
    frame = np.full((96, 128, 3), 200, dtype=np.uint8)
    before = frame.copy()
    out = annotate_frame(frame, ["step 3", "coverage 0.42"])
    assert out.shape == frame.shape and out.dtype == np.uint8
    np.testing.assert_array_equal(frame, before)  # the input is not drawn on
    assert np.any(out[:16, :40] != frame[:16, :40])
    # The box is dark: the region's mean drops well below the background.
    assert out[:16, :40].mean() < 150
    np.testing.assert_array_equal(out[-20:, -20:], frame[-20:, -20:])


def test_annotate_frame_without_text_is_a_copy() -> None:
    frame = make_frames(1)[0]
    out = annotate_frame(frame, [])
    np.testing.assert_array_equal(out, frame)
    assert out is not frame


def test_annotate_frame_rejects_non_rgb() -> None:
    with pytest.raises(ValueError, match="uint8"):
        annotate_frame(np.zeros((8, 8), dtype=np.uint8), ["x"])


def test_gif_round_trip(tmp_path: Path) -> None:
    frames = make_frames(5)
    path = tmp_path / "sub" / "episode.gif"
    write_video(frames, path, fps=10)
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == 5
        assert gif.size == (40, 30)
        assert gif.info.get("loop") == 0
        assert gif.info.get("duration") == 100
    assert [p.name for p in path.parent.iterdir()] == ["episode.gif"]


def test_mp4_has_ftyp_and_even_size(tmp_path: Path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    frames = make_frames(6, height=21, width=33)
    path = tmp_path / "episode.mp4"
    write_video(frames, path, fps=10)
    data = path.read_bytes()
    assert len(data) > 100
    assert data[4:8] == b"ftyp"
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    assert tuple(meta["size"]) == (34, 22)  # padded to even sides for H.264
    assert sum(1 for _ in reader) == 6
    assert [p.name for p in tmp_path.iterdir()] == ["episode.mp4"]


def test_mp4_without_imageio_ffmpeg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(NotAvailableError, match=r"vqbet-cli\[video\]"):
        write_video(make_frames(2), tmp_path / "episode.mp4", fps=10)
    assert not any(tmp_path.iterdir())


def test_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"\.gif.*\.mp4"):
        write_video(make_frames(2), tmp_path / "episode.avi", fps=10)
    assert not any(tmp_path.iterdir())


def test_bad_frames(tmp_path: Path) -> None:
    path = tmp_path / "episode.gif"
    with pytest.raises(UsageError, match="no frames"):
        write_video([], path, fps=10)
    mixed = make_frames(2) + make_frames(1, height=31)
    with pytest.raises(UsageError, match="frame 2"):
        write_video(mixed, path, fps=10)
    with pytest.raises(UsageError, match="uint8"):
        write_video([np.zeros((4, 4, 3), dtype=np.float32)], path, fps=10)
    with pytest.raises(UsageError, match="fps"):
        write_video(make_frames(2), path, fps=0)
    assert not any(tmp_path.iterdir())


def test_failed_write_keeps_existing_file(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    path = tmp_path / "episode.gif"
    path.write_bytes(b"previous video")

    def half_write(frames: list[np.ndarray], target: Path, fps: float) -> None:
        target.write_bytes(b"GIF89a partial")
        raise RuntimeError("encoder died")

    monkeypatch.setattr(video, "_write_gif", half_write)
    with pytest.raises(RuntimeError, match="encoder died"):
        write_video(make_frames(3), path, fps=10)
    assert path.read_bytes() == b"previous video"
    assert [p.name for p in tmp_path.iterdir()] == ["episode.gif"]


def test_replaces_existing_file_once_complete(tmp_path: Path) -> None:
    path = tmp_path / "episode.gif"
    path.write_bytes(b"previous video")
    write_video(make_frames(2), path, fps=5)
    with Image.open(path) as gif:
        assert gif.n_frames == 2
        assert gif.info.get("duration") == 200
