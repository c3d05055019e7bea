"""Camera streams in mp4 files, decoded and encoded with PyAV (the `lerobot` extra).

A file may hold several episodes one after another (LeRobot's layout): readers take an
episode's frames by their time in the file, and check every frame's time against the
frame rate, so a stream with dropped or duplicated frames is refused rather than shifted.
"""

from __future__ import annotations

from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.errors import DataError, UsageError

# How far a frame's time may lie from where the frame rate puts it (LeRobot's reader
# uses the same tolerance when it looks frames up by timestamp).
TIME_TOLERANCE_S = 1e-4
# The encoders `--codec` names, by the name LeRobot's info.json records.
ENCODERS = {"h264": "libx264", "av1": "libsvtav1", "hevc": "libx265"}


def require_av() -> Any:
    try:
        import av
    except ImportError as exc:
        raise UsageError(
            "mp4 camera streams need PyAV: pip install 'vqbet-cli[lerobot]' (or pip install av)"
        ) from exc
    return av


def decodable(codec: str) -> bool:
    """True when PyAV has a decoder for `codec` (a name as info.json records it)."""
    av = require_av()
    try:
        av.codec.Codec(codec, "r")
    except Exception:  # PyAV raises its own UnknownCodecError, or ValueError
        return False
    return True


class FrameReader:
    """The frames of one mp4 file, read forward; reopened when asked for an earlier time."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(f"{self.path}: no such video file")
        self._container: Any = None
        self._frames: Iterator[tuple[float, np.ndarray]] | None = None
        self._ahead: tuple[float, np.ndarray] | None = None
        self._last_time = -np.inf

    def _open(self) -> None:
        av = require_av()
        self.close()
        try:
            self._container = av.open(str(self.path))
            stream = self._container.streams.video[0]
        except (IndexError, av.error.FFmpegError) as exc:
            raise DataError(f"{self.path}: not a readable video ({exc})") from exc
        if stream.codec_context is None or not decodable(stream.codec_context.name):
            raise DataError(f"{self.path}: no decoder for its codec")
        stream.thread_type = "AUTO"
        self._frames = self._decode(stream)
        self._ahead = None
        self._last_time = -np.inf

    def _decode(self, stream: Any) -> Iterator[tuple[float, np.ndarray]]:
        av = require_av()
        try:
            for frame in self._container.decode(stream):
                yield float(frame.time), frame.to_ndarray(format="rgb24")
        except av.error.FFmpegError as exc:
            raise DataError(f"{self.path}: cannot decode ({exc})") from exc

    def _next(self) -> tuple[float, np.ndarray] | None:
        if self._ahead is not None:
            item, self._ahead = self._ahead, None
            return item
        assert self._frames is not None
        return next(self._frames, None)

    def frames(self, start_s: float, count: int, fps: float, what: str) -> np.ndarray:
        """`count` frames (count, H, W, 3) uint8 at `start_s + k / fps`, k = 0..count-1.

        `what` names the episode in errors. Frames before `start_s` are skipped; a frame
        missing, or one off its time by more than TIME_TOLERANCE_S, is refused."""
        if self._frames is None or start_s < self._last_time - TIME_TOLERANCE_S:
            self._open()
        out: list[np.ndarray] = []
        while len(out) < count:
            item = self._next()
            expected = start_s + len(out) / fps
            if item is None:
                raise DataError(
                    f"{self.path}: {what} needs {count} frames from {start_s:.4f} s, the "
                    f"video ends after {len(out)}; nothing was written"
                )
            time, pixels = item
            if not out and time < start_s - TIME_TOLERANCE_S:
                continue
            if abs(time - expected) > TIME_TOLERANCE_S:
                raise DataError(
                    f"{self.path}: {what} frame {len(out)} is at {time:.4f} s, expected "
                    f"{expected:.4f} s at {fps:g} fps; nothing was written"
                )
            out.append(pixels)
            self._last_time = time
        return np.stack(out)

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
        self._container, self._frames = None, None

    def __enter__(self) -> FrameReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FrameWriter:
    """Frames appended to one mp4 file at a fixed rate; `seconds` is the time written so far."""

    def __init__(self, path: Path, fps: int, codec: str = "h264", crf: int = 18) -> None:
        av = require_av()
        if codec not in ENCODERS:
            raise UsageError(f"unknown video codec '{codec}' (choose {', '.join(ENCODERS)})")
        self.path, self.fps, self.codec = Path(path), int(fps), codec
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), "w")
        self._stream = self._container.add_stream(ENCODERS[codec], rate=self.fps)
        self._stream.pix_fmt = "yuv420p"
        # Every other frame a key frame: an episode's first frame is found without
        # decoding far back, as LeRobot's recorder does it.
        self._stream.options = {"crf": str(crf), "g": "2"}
        self._count = 0
        self.bytes = 0

    @property
    def seconds(self) -> float:
        return self._count / self.fps

    def write(self, frames: np.ndarray) -> None:
        """Append (N, H, W, 3) uint8 frames; height and width must be even (yuv420p)."""
        av = require_av()
        if self._count == 0:
            height, width = frames.shape[1:3]
            if height % 2 or width % 2:
                raise DataError(
                    f"{self.path}: frames of {height}x{width} cannot be encoded as yuv420p "
                    "(height and width must be even)"
                )
            self._stream.height, self._stream.width = int(height), int(width)
        for pixels in frames:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(pixels), format="rgb24")
            frame.pts, frame.time_base = self._count, Fraction(1, self.fps)
            self._mux(self._stream.encode(frame))
            self._count += 1

    def _mux(self, packets: Any) -> None:
        for packet in packets:
            self.bytes += packet.size
            self._container.mux(packet)

    def close(self) -> None:
        if self._container is None:
            return
        self._mux(self._stream.encode())
        self._container.close()
        self._container = None

    def info(self) -> dict[str, Any]:
        """The `info` LeRobot's info.json gives a video feature."""
        return {
            "video.height": int(self._stream.height),
            "video.width": int(self._stream.width),
            "video.codec": self.codec,
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": False,
            "video.fps": self.fps,
            "video.channels": 3,
            "has_audio": False,
        }
