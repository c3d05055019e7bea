"""Robot cameras: a RealSense (pyrealsense2) or any camera OpenCV opens, as RGB frames of
the size a policy was trained on. Each backend is an optional extra imported only when a
camera of its kind is opened, so a robot without cameras needs neither.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from vqbet_cli.errors import RobotError, UsageError

CAMERA_KINDS = ("realsense", "opencv")
INSTALL_HINTS = {
    "realsense": ("pyrealsense2", "pip install 'vqbet-cli[realsense]'"),
    "opencv": ("cv2", "pip install 'vqbet-cli[opencv]'"),
}


class Camera(Protocol):
    """A source of RGB frames: `read()` the newest as (H, W, 3) uint8, `close()` it."""

    def read(self) -> np.ndarray: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class CameraConfig:
    kind: str  # one of CAMERA_KINDS
    size: tuple[int, int] = (96, 96)  # the frames a policy reads (height, width)
    device: int | str = 0  # OpenCV: a device index or a path / URL; RealSense: ignored
    capture: tuple[int, int] = (480, 640)  # what the sensor is asked for (height, width)
    fps: int = 15

    @classmethod
    def from_options(cls, options: dict[str, Any]) -> CameraConfig:
        kind = options.get("kind")
        if kind not in CAMERA_KINDS:
            raise UsageError(f"camera kind must be one of {', '.join(CAMERA_KINDS)}, not {kind!r}")
        size = _pair(options.get("size", (96, 96)), "size")
        capture = _pair(options.get("capture", (480, 640)), "capture")
        fps = options.get("fps", 15)
        if not isinstance(fps, int) or fps < 1:
            raise UsageError(f"camera fps must be an integer >= 1, not {fps!r}")
        return cls(kind, size, options.get("device", 0), capture, fps)


def _pair(value: Any, name: str) -> tuple[int, int]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int) and v >= 1 for v in value)
    ):
        raise UsageError(f"camera {name} must be [height, width] in pixels, not {value!r}")
    return int(value[0]), int(value[1])


def import_backend(kind: str) -> Any:
    """The backend module of a camera kind, or a RobotError naming what to install."""
    module, hint = INSTALL_HINTS[kind]
    try:
        return importlib.import_module(module)
    except ImportError:
        raise RobotError(
            f"a {kind} camera needs the {module} package, which is not installed: {hint}"
        ) from None


def resized(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """`frame` (H, W, 3) cut to the aspect of `size` around its centre, then sampled to
    `size` by the mean of each output pixel's source block (no library needed)."""
    height, width = size
    h, w = frame.shape[:2]
    # The largest centred crop with the target's aspect ratio.
    if h * width > w * height:
        crop_h, crop_w = max(1, w * height // width), w
    else:
        crop_h, crop_w = h, max(1, h * width // height)
    top, left = (h - crop_h) // 2, (w - crop_w) // 2
    crop = frame[top : top + crop_h, left : left + crop_w].astype(np.float32)
    rows = np.linspace(0, crop_h, height + 1).astype(int)
    cols = np.linspace(0, crop_w, width + 1).astype(int)
    # Block means through cumulative sums over rows, then columns.
    summed = np.cumsum(np.cumsum(np.pad(crop, ((1, 0), (1, 0), (0, 0))), axis=0), axis=1)
    r0, r1 = rows[:-1], np.maximum(rows[1:], rows[:-1] + 1)
    c0, c1 = cols[:-1], np.maximum(cols[1:], cols[:-1] + 1)
    total = summed[r1][:, c1] - summed[r0][:, c1] - summed[r1][:, c0] + summed[r0][:, c0]
    area = ((r1 - r0)[:, None] * (c1 - c0)[None, :])[..., None]
    return np.clip(np.rint(total / area), 0, 255).astype(np.uint8)


class RealSenseCamera:
    """The colour stream of an Intel RealSense (Stretch's head camera is a D435i)."""

    def __init__(self, config: CameraConfig) -> None:
        rs = import_backend("realsense")
        self.config = config
        self.pipeline = rs.pipeline()
        settings = rs.config()
        height, width = config.capture
        settings.enable_stream(rs.stream.color, width, height, rs.format.rgb8, config.fps)
        try:
            self.pipeline.start(settings)
        except RuntimeError as exc:
            raise RobotError(f"the RealSense camera did not start: {exc}") from None

    def read(self) -> np.ndarray:
        frames = self.pipeline.wait_for_frames()
        color = frames.get_color_frame()
        if not color:
            raise RobotError("the RealSense camera gave no colour frame")
        return resized(np.asanyarray(color.get_data()), self.config.size)

    def close(self) -> None:
        self.pipeline.stop()


class OpenCVCamera:
    """Any camera OpenCV's VideoCapture opens (a USB webcam, a video file, a stream URL)."""

    def __init__(self, config: CameraConfig) -> None:
        cv2 = import_backend("opencv")
        self.config = config
        self._cv2 = cv2
        self.capture = cv2.VideoCapture(config.device)
        if not self.capture.isOpened():
            raise RobotError(f"OpenCV could not open camera {config.device!r}")
        height, width = config.capture
        self.capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        self.capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)

    def read(self) -> np.ndarray:
        ok, frame = self.capture.read()
        if not ok or frame is None:
            raise RobotError(f"camera {self.config.device!r} gave no frame")
        rgb = self._cv2.cvtColor(frame, self._cv2.COLOR_BGR2RGB)  # OpenCV reads BGR
        return resized(np.asarray(rgb), self.config.size)

    def close(self) -> None:
        self.capture.release()


def open_camera(config: CameraConfig) -> Camera:
    """A started camera of the configured kind."""
    if config.kind == "realsense":
        return RealSenseCamera(config)
    return OpenCVCamera(config)
