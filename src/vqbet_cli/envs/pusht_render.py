"""A numpy-only rasterizer for the PushT scene (the environment's `rgb_array` frames).

The world is 512x512 units with y pointing down, so world (x, y) lands at image column
x * size / 512 and row y * size / 512, the same convention as the pygame frames recorded in
the Diffusion Policy PushT demos (pymunk's `positive_y_is_up = False`; no flip), apart
from the half-unit offset described at PIXEL_OFFSET.

Each shape is sampled `supersample` x `supersample` times per output pixel at sub-pixel
centres, only inside the shape's bounding box, and its coverage is blended over what was
drawn before (painter's order). That equals box-averaging a full supersampled render except
where edges of two different shapes cross the same output pixel, and it never touches the
full supersampled canvas, which is what keeps a 512x512 frame cheap.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from vqbet_cli.envs.pusht_geometry import (
    AGENT_RADIUS,
    GOAL_POSE,
    WALL_RADIUS,
    WALL_SEGMENTS,
    WORLD_SIZE,
    t_parts_world,
)

WHITE = (255, 255, 255)
GOAL_COLOR = (144, 238, 144)  # LightGreen
BLOCK_COLOR = (119, 136, 153)  # LightSlateGray
AGENT_COLOR = (65, 105, 225)  # RoyalBlue
WALL_COLOR = (211, 211, 211)  # LightGray


def _light(color: tuple[int, int, int]) -> tuple[int, int, int]:
    # The demos' drawing code fills a shape 1.2x brighter than its edge colour.
    r, g, b = (min(255, round(1.2 * c)) for c in color)
    return r, g, b


# The recorded frames draw the block as a light fill with a LightSlateGray rim (radius-2 fat
# lines on every polygon edge, so the bar/stem seam shows too) and the agent as a RoyalBlue
# ring around a light disc; copying that halves the error against the demo frames.
BLOCK_FILL_COLOR = _light(BLOCK_COLOR)  # (143, 163, 184)
AGENT_FILL_COLOR = _light(AGENT_COLOR)  # (78, 126, 255)
OUTLINE_RADIUS = 2.0
AGENT_RIM = 4.0


# pygame paints world coordinate c into pixel c, whose centre is at c + 0.5, so the recorded
# frames sit half a world unit right and down of the exact geometry (e.g. the walls fill
# rows 3-7 and 504-508 of 512). Matching it takes the demo error from 1.1 to 0.6 at size 96.
PIXEL_OFFSET = 0.5


_Box = tuple[int, int, int, int]  # output-pixel rows [r0, r1) and columns [c0, c1)


@lru_cache(maxsize=16)
def _sample_coords(size: int, supersample: int) -> np.ndarray:
    """World coordinate of every sub-pixel centre along one axis (same for x and y).

    The grid is separable, so one axis is enough: a 2-D test is a broadcast of a row
    slice against a column slice.
    """
    n = size * supersample
    # float32 halves the cost of the mask arithmetic; 512 units need ~1e-4 resolution only.
    coords = ((np.arange(n, dtype=np.float64) + 0.5) * (WORLD_SIZE / n)).astype(np.float32)
    coords.setflags(write=False)  # shared between calls through the cache
    return coords


def _pixel_box(lo: np.ndarray, hi: np.ndarray, size: int) -> _Box | None:
    """Output pixels touched by the world box [lo, hi], clipped to the image."""
    scale = size / WORLD_SIZE
    c0, r0 = (max(0, math.floor(v * scale)) for v in lo)
    c1, r1 = (min(size, math.floor(v * scale) + 1) for v in hi)
    if r0 >= r1 or c0 >= c1:
        return None
    return r0, r1, c0, c1


def _sub_box(lo: np.ndarray, hi: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[slice, slice]:
    """Row and column slices of the samples inside world box [lo, hi] (xs, ys ascending)."""
    cols = slice(int(np.searchsorted(xs, lo[0])), int(np.searchsorted(xs, hi[0], "right")))
    rows = slice(int(np.searchsorted(ys, lo[1])), int(np.searchsorted(ys, hi[1], "right")))
    return rows, cols


def _convex_mask(poly: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Samples inside a convex polygon: on the inner side of every edge."""
    # Orient the edge normals inward whatever the winding of the vertices.
    x, y = poly[:, 0], poly[:, 1]
    area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    sign = 1.0 if area2 >= 0 else -1.0
    mask = np.ones((ys.size, xs.size), dtype=bool)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        ex, ey = b - a
        # cross(edge, p - a) >= 0 on the inner side of a positively wound polygon.
        mask &= sign * (ex * (ys[:, None] - a[1]) - ey * (xs[None, :] - a[0])) >= 0
    return mask


def _capsule_mask(
    a: np.ndarray, b: np.ndarray, radius: float, xs: np.ndarray, ys: np.ndarray
) -> np.ndarray:
    """Samples within `radius` of segment ab (pymunk's fat segment)."""
    d = b - a
    px, py = xs[None, :] - a[0], ys[:, None] - a[1]
    t = np.clip((px * d[0] + py * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return (px - t * d[0]) ** 2 + (py - t * d[1]) ** 2 <= radius * radius


def _circle_mask(centre: np.ndarray, radius: float, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    return (xs[None, :] - centre[0]) ** 2 + (ys[:, None] - centre[1]) ** 2 <= radius * radius


class _Canvas:
    """Output image in float; shapes are blended in as supersampled coverage."""

    def __init__(self, size: int, supersample: int) -> None:
        self.size = size
        self.ss = supersample
        self.coords = _sample_coords(size, supersample)
        self.img = np.empty((size, size, 3), dtype=np.float32)
        self.img[:] = WHITE

    def region(self, lo: np.ndarray, hi: np.ndarray) -> tuple[_Box, np.ndarray, np.ndarray] | None:
        """Pixel box covering world box [lo, hi] and the sample coordinates inside it."""
        box = _pixel_box(lo, hi, self.size)
        if box is None:
            return None
        r0, r1, c0, c1 = box
        ss = self.ss
        return box, self.coords[c0 * ss : c1 * ss], self.coords[r0 * ss : r1 * ss]

    def blend(self, box: _Box, layers: list[tuple[np.ndarray, tuple[int, int, int]]]) -> None:
        """Paint sample masks bottom to top (exactly, per sample), then blend their coverage.

        Keeping a whole shape's layers (fill, outline) in one call makes its inner edges
        exact; only edges of different shapes sharing an output pixel are approximated.
        """
        r0, r1, c0, c1 = box
        h, w, ss = r1 - r0, c1 - c0, self.ss
        covered = np.zeros_like(layers[0][0])
        total = np.zeros((h, w), dtype=np.float32)
        paint = np.zeros((h, w, 3), dtype=np.float32)
        for mask, color in reversed(layers):
            visible = mask & ~covered
            covered |= mask
            cover = visible.reshape(h, ss, w, ss).mean(axis=(1, 3), dtype=np.float32)
            total += cover
            paint += cover[..., None] * np.asarray(color, dtype=np.float32)
        region = self.img[r0:r1, c0:c1]
        region *= 1.0 - total[..., None]
        region += paint


def _draw_t(
    canvas: _Canvas,
    pose: Sequence[float],
    fill: tuple[int, int, int],
    outline: tuple[int, int, int] | None,
) -> None:
    polys = t_parts_world(pose)
    pts = np.concatenate(polys)
    pad = OUTLINE_RADIUS if outline is not None else 0.0
    found = canvas.region(pts.min(axis=0) - pad, pts.max(axis=0) + pad)
    if found is None:
        return
    box, xs, ys = found
    body = np.zeros((ys.size, xs.size), dtype=bool)
    for poly in polys:
        rows, cols = _sub_box(poly.min(axis=0), poly.max(axis=0), xs, ys)
        body[rows, cols] |= _convex_mask(poly, xs[cols], ys[rows])
    layers = [(body, fill)]
    if outline is not None:
        # Every polygon edge gets a fat line, the bar/stem seam included, as in the demos.
        rim = np.zeros_like(body)
        for poly in polys:
            for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
                lo, hi = np.minimum(a, b) - OUTLINE_RADIUS, np.maximum(a, b) + OUTLINE_RADIUS
                rows, cols = _sub_box(lo, hi, xs, ys)
                rim[rows, cols] |= _capsule_mask(a, b, OUTLINE_RADIUS, xs[cols], ys[rows])
        layers.append((rim, outline))
    canvas.blend(box, layers)


def _draw_agent(canvas: _Canvas, centre: np.ndarray) -> None:
    found = canvas.region(centre - AGENT_RADIUS, centre + AGENT_RADIUS)
    if found is None:
        return
    box, xs, ys = found
    canvas.blend(
        box,
        [
            (_circle_mask(centre, AGENT_RADIUS, xs, ys), AGENT_COLOR),
            (_circle_mask(centre, AGENT_RADIUS - AGENT_RIM, xs, ys), AGENT_FILL_COLOR),
        ],
    )


def _draw_walls(canvas: _Canvas) -> None:
    for segment in WALL_SEGMENTS:
        a, b = np.asarray(segment) + PIXEL_OFFSET
        found = canvas.region(np.minimum(a, b) - WALL_RADIUS, np.maximum(a, b) + WALL_RADIUS)
        if found is not None:
            box, xs, ys = found
            canvas.blend(box, [(_capsule_mask(a, b, WALL_RADIUS, xs, ys), WALL_COLOR)])


def _shifted(pose: Sequence[float]) -> tuple[float, float, float]:
    x, y, angle = (float(v) for v in pose)
    return x + PIXEL_OFFSET, y + PIXEL_OFFSET, angle


def render_pusht(
    agent_pos: Sequence[float],
    block_pose: Sequence[float],
    size: int = 96,
    goal_pose: Sequence[float] = GOAL_POSE,
    supersample: int = 4,
) -> np.ndarray:
    """Draw the PushT scene as a (size, size, 3) uint8 RGB image.

    agent_pos is the agent's world (x, y); block_pose and goal_pose are (x, y, angle) of the
    T's body frame, in the 512x512 world with y down. Drawn in order goal, walls, block,
    agent; `supersample` samples per pixel side set the anti-aliasing (1 turns it off).
    """
    if size < 1 or supersample < 1:
        raise ValueError(f"size and supersample must be >= 1, got {size} and {supersample}")
    if len(agent_pos) < 2 or len(block_pose) != 3 or len(goal_pose) != 3:
        raise ValueError("agent_pos needs (x, y); block_pose and goal_pose need (x, y, angle)")
    canvas = _Canvas(int(size), int(supersample))
    _draw_t(canvas, _shifted(goal_pose), GOAL_COLOR, None)
    _draw_walls(canvas)
    _draw_t(canvas, _shifted(block_pose), BLOCK_FILL_COLOR, BLOCK_COLOR)
    _draw_agent(canvas, np.asarray(agent_pos, dtype=np.float64)[:2] + PIXEL_OFFSET)
    return np.rint(canvas.img).clip(0, 255).astype(np.uint8)
