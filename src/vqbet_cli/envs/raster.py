"""A numpy-only rasteriser for top-down 2-D scenes, shared by the environments' renderers.

A canvas spans CANVAS_UNITS world units on each side at any output size. Each shape is
sampled `supersample` x `supersample` times per output pixel at sub-pixel centres, only
inside its bounding box, and its coverage is blended over what was drawn before (painter's
order).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

# World units across a canvas (PushT's world; other scenes map theirs onto it).
CANVAS_UNITS = 512.0


WHITE = (255, 255, 255)


Box = tuple[int, int, int, int]  # output-pixel rows [r0, r1) and columns [c0, c1)


@lru_cache(maxsize=16)
def _sample_coords(size: int, supersample: int) -> np.ndarray:
    """World coordinate of every sub-pixel centre along one axis (same for x and y).

    The grid is separable, so one axis is enough: a 2-D test is a broadcast of a row
    slice against a column slice.
    """
    n = size * supersample
    # float32 halves the cost of the mask arithmetic; 512 units need ~1e-4 resolution only.
    coords = ((np.arange(n, dtype=np.float64) + 0.5) * (CANVAS_UNITS / n)).astype(np.float32)
    coords.setflags(write=False)  # shared between calls through the cache
    return coords


def _pixel_box(lo: np.ndarray, hi: np.ndarray, size: int) -> Box | None:
    """Output pixels touched by the world box [lo, hi], clipped to the image."""
    scale = size / CANVAS_UNITS
    c0, r0 = (max(0, math.floor(v * scale)) for v in lo)
    c1, r1 = (min(size, math.floor(v * scale) + 1) for v in hi)
    if r0 >= r1 or c0 >= c1:
        return None
    return r0, r1, c0, c1


def sub_box(lo: np.ndarray, hi: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[slice, slice]:
    """Row and column slices of the samples inside world box [lo, hi] (xs, ys ascending)."""
    cols = slice(int(np.searchsorted(xs, lo[0])), int(np.searchsorted(xs, hi[0], "right")))
    rows = slice(int(np.searchsorted(ys, lo[1])), int(np.searchsorted(ys, hi[1], "right")))
    return rows, cols


def convex_mask(poly: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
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


def capsule_mask(
    a: np.ndarray, b: np.ndarray, radius: float, xs: np.ndarray, ys: np.ndarray
) -> np.ndarray:
    """Samples within `radius` of segment ab (pymunk's fat segment)."""
    d = b - a
    px, py = xs[None, :] - a[0], ys[:, None] - a[1]
    t = np.clip((px * d[0] + py * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return (px - t * d[0]) ** 2 + (py - t * d[1]) ** 2 <= radius * radius


def circle_mask(centre: np.ndarray, radius: float, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    return (xs[None, :] - centre[0]) ** 2 + (ys[:, None] - centre[1]) ** 2 <= radius * radius


class Canvas:
    """Output image in float; shapes are blended in as supersampled coverage."""

    def __init__(self, size: int, supersample: int) -> None:
        self.size = size
        self.ss = supersample
        self.coords = _sample_coords(size, supersample)
        self.img = np.empty((size, size, 3), dtype=np.float32)
        self.img[:] = WHITE

    def region(self, lo: np.ndarray, hi: np.ndarray) -> tuple[Box, np.ndarray, np.ndarray] | None:
        """Pixel box covering world box [lo, hi] and the sample coordinates inside it."""
        box = _pixel_box(lo, hi, self.size)
        if box is None:
            return None
        r0, r1, c0, c1 = box
        ss = self.ss
        return box, self.coords[c0 * ss : c1 * ss], self.coords[r0 * ss : r1 * ss]

    def blend(self, box: Box, layers: list[tuple[np.ndarray, tuple[int, int, int]]]) -> None:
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
