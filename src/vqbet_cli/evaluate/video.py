"""Rollout videos: text overlays on frames, and GIF or MP4 files written atomically.

GIFs need only Pillow. MP4s are H.264 through the ffmpeg binary that `imageio-ffmpeg`
ships (the `video` extra). A video is written to a temporary file beside its destination
and renamed into place, so an existing video is never replaced by a half-written one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import default_file_mode
from vqbet_cli.errors import NotAvailableError, UsageError

SUFFIXES = (".gif", ".mp4")
BOX_ALPHA = 170  # opacity of the dark box behind overlay text (0-255)


def annotate_frame(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """A copy of an (H, W, 3) uint8 frame with `lines` written top-left on a dark box."""
    from PIL import Image, ImageDraw

    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"a frame is (H, W, 3) uint8, got {frame.shape} {frame.dtype}")
    text = "\n".join(str(line) for line in lines)
    if not text.strip():
        return frame.copy()
    height, width = frame.shape[:2]
    font = _font(height)
    image = Image.fromarray(frame).convert("RGBA")
    overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    pad = max(1, height // 64)
    left, top, right, bottom = draw.multiline_textbbox((pad, pad), text, font=font, spacing=1)
    draw.rectangle(
        (0, 0, min(width - 1, right + pad), min(height - 1, bottom + pad)),
        fill=(0, 0, 0, BOX_ALPHA),
    )
    draw.multiline_text((pad, pad), text, font=font, fill=(255, 255, 255, 255), spacing=1)
    return np.asarray(Image.alpha_composite(image, overlay).convert("RGB"), dtype=np.uint8)


def _font(height: int) -> Any:
    """Pillow's default font, sized to the frame where FreeType is available."""
    from PIL import ImageFont

    try:
        # About 20 lines fit a frame: readable at 96 px without covering a 512 px one.
        return ImageFont.load_default(size=max(8, height // 20))
    except (ImportError, OSError, TypeError):
        # No FreeType (or an old Pillow): the fixed-size bitmap font.
        return ImageFont.load_default()


def write_video(frames: Sequence[np.ndarray], path: Path, fps: float) -> None:
    """Write (H, W, 3) uint8 frames as a .gif or .mp4 at `fps` frames per second.

    The file appears at `path` only once complete; on any failure a previous file there
    is left as it was.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(
            f"{path}: unsupported video format '{path.suffix}' (use {' or '.join(SUFFIXES)})"
        )
    if not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"fps must be a positive number, not {fps}")
    frames = _checked_frames(frames)
    writer = _write_gif if suffix == ".gif" else _write_mp4
    if suffix == ".mp4":
        _require_ffmpeg()
    path.parent.mkdir(parents=True, exist_ok=True)
    # The temporary keeps the suffix: ffmpeg picks the container from the file name.
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        # mkstemp makes the file private; a video gets the usual permissions instead.
        os.chmod(tmp, default_file_mode())
        writer(frames, tmp, float(fps))
        if tmp.stat().st_size == 0:
            raise OSError(f"{path}: the video encoder wrote nothing")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _checked_frames(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The frames as arrays, all (H, W, 3) uint8 of one shape, or a UsageError."""
    arrays = [np.asarray(frame) for frame in frames]
    if not arrays:
        raise UsageError("no frames to write")
    first = arrays[0]
    for i, frame in enumerate(arrays):
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise UsageError(f"frame {i} is {frame.shape} {frame.dtype}, not (H, W, 3) uint8")
        if frame.shape != first.shape:
            raise UsageError(
                f"frame {i} is {frame.shape[1]}x{frame.shape[0]}, frame 0 is "
                f"{first.shape[1]}x{first.shape[0]}: all frames need one size"
            )
    return arrays


def _write_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=max(1, round(1000.0 / fps)),
        loop=0,
    )


def _require_ffmpeg() -> Any:
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise NotAvailableError(
            'mp4 videos need imageio-ffmpeg: pip install "vqbet-cli[video]" (or write a .gif)'
        ) from exc
    return imageio_ffmpeg


def _write_mp4(frames: list[np.ndarray], path: Path, fps: float) -> None:
    imageio_ffmpeg = _require_ffmpeg()
    height, width = frames[0].shape[:2]
    # H.264 with 4:2:0 chroma needs even sides: repeat the last row/column where odd.
    pad = ((0, height % 2), (0, width % 2), (0, 0))
    size = (width + width % 2, height + height % 2)
    writer = imageio_ffmpeg.write_frames(
        str(path),
        size,
        fps=fps,
        codec="libx264",
        pix_fmt_in="rgb24",
        pix_fmt_out="yuv420p",
        macro_block_size=2,  # sides are even already: no rescaling
        ffmpeg_log_level="error",
    )
    writer.send(None)
    try:
        for frame in frames:
            if pad[0][1] or pad[1][1]:
                frame = np.pad(frame, pad, mode="edge")
            writer.send(np.ascontiguousarray(frame))
    finally:
        # Closing flushes and waits for ffmpeg, also when a frame failed to go through.
        writer.close()


def episode_frames(episodes: Sequence[Any], score_name: str) -> list[np.ndarray]:
    """Rendered rollouts (with frames, codes and scores recorded) one after another, each
    frame marked with its episode's seed, the step, the score and the codes behind it."""
    frames: list[np.ndarray] = []
    for episode in episodes:
        for step, frame in enumerate(episode.frames):
            lines = [f"seed {episode.seed}  step {step}"]
            if step > 0 and step - 1 < len(episode.scores):
                lines.append(f"{score_name} {episode.scores[step - 1]:.3g}")
            if step > 0 and step - 1 < len(episode.codes):
                lines.append("codes " + " ".join(str(int(c)) for c in episode.codes[step - 1]))
            frames.append(annotate_frame(frame, lines))
    return frames
