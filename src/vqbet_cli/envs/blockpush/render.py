"""A numpy-only top-down rasterizer for the BlockPush scene (the `rgb_array` frames).

The image shows the square VIEW of the world (1 m wide, centred on the workspace) with x to
the right and y up: world (x, y) lands at column (x - VIEW_X0) / VIEW_SPAN * size and row
(VIEW_Y1 - y) / VIEW_SPAN * size, so the blocks start near the bottom and the targets lie
near the top. Drawn in order: each target's goal region (a light disc of radius
GOAL_DISTANCE) with its square pose inside, the blocks, the pusher. The anti-aliased canvas
is the shared one (`envs/raster.py`), which spans 512 units; metres are mapped onto it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vqbet_cli.envs.blockpush.env import BLOCK_SIZE, GOAL_DISTANCE, PUSHER_RADIUS
from vqbet_cli.envs.raster import CANVAS_UNITS, Canvas, circle_mask, convex_mask

VIEW_X0, VIEW_Y1, VIEW_SPAN = -0.1, 0.5, 1.0  # left edge, top edge, width = height (m)


TARGET_COLORS = ((190, 235, 190), (250, 235, 170))  # light green, light yellow
TARGET_POSE_COLORS = ((150, 210, 150), (230, 205, 120))
BLOCK_COLORS = ((205, 60, 55), (50, 110, 200))  # red, blue
PUSHER_COLOR = (60, 60, 60)


def _to_canvas(x: float, y: float) -> np.ndarray:
    scale = CANVAS_UNITS / VIEW_SPAN
    return np.array([(x - VIEW_X0) * scale, (VIEW_Y1 - y) * scale])


def _square(x: float, y: float, yaw: float, edge: float) -> np.ndarray:
    """The square's corners (4, 2) in canvas units."""
    c, s, h = math.cos(yaw), math.sin(yaw), edge / 2
    corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
    return np.stack([_to_canvas(x + c * u - s * v, y + s * u + c * v) for u, v in corners])


def _draw_target(canvas: Canvas, pose: Sequence[float], k: int) -> None:
    centre = _to_canvas(pose[0], pose[1])
    radius = GOAL_DISTANCE * CANVAS_UNITS / VIEW_SPAN
    found = canvas.region(centre - radius, centre + radius)
    if found is None:
        return
    box, xs, ys = found
    square = _square(pose[0], pose[1], pose[2], BLOCK_SIZE)
    canvas.blend(
        box,
        [
            (circle_mask(centre, radius, xs, ys), TARGET_COLORS[k]),
            (convex_mask(square, xs, ys), TARGET_POSE_COLORS[k]),
        ],
    )


def _draw_block(canvas: Canvas, pose: Sequence[float], k: int) -> None:
    square = _square(pose[0], pose[1], pose[2], BLOCK_SIZE)
    found = canvas.region(square.min(axis=0), square.max(axis=0))
    if found is not None:
        box, xs, ys = found
        canvas.blend(box, [(convex_mask(square, xs, ys), BLOCK_COLORS[k])])


def _draw_pusher(canvas: Canvas, x: float, y: float) -> None:
    centre = _to_canvas(x, y)
    radius = PUSHER_RADIUS * CANVAS_UNITS / VIEW_SPAN
    found = canvas.region(centre - radius, centre + radius)
    if found is not None:
        box, xs, ys = found
        canvas.blend(box, [(circle_mask(centre, radius, xs, ys), PUSHER_COLOR)])


def render_blockpush(state: Sequence[float], size: int = 96, supersample: int = 4) -> np.ndarray:
    """Draw a BlockPush scene, given as a `BlockPushEnv.get_state()` vector, as a
    (size, size, 3) uint8 RGB image; `supersample` samples per pixel side anti-alias it."""
    if size < 1 or supersample < 1:
        raise ValueError(f"size and supersample must be >= 1, got {size} and {supersample}")
    s = [float(v) for v in state]
    if len(s) < 14:
        raise ValueError("state needs blocks, targets and the pusher (get_state's layout)")
    canvas = Canvas(int(size), int(supersample))
    for k in range(2):
        _draw_target(canvas, s[6 + 3 * k : 9 + 3 * k], k)
    for k in range(2):
        _draw_block(canvas, s[3 * k : 3 * k + 3], k)
    _draw_pusher(canvas, s[12], s[13])
    return np.rint(canvas.img).clip(0, 255).astype(np.uint8)
