"""Car boxes: whether oriented rectangles overlap (the separating-axis test), vectorised, for
the expert's yielding check and the plans' collision metric."""

from __future__ import annotations

import numpy as np

CAR_LENGTH = 5.0  # metres: highway-env's vehicles
CAR_WIDTH = 2.0


def corners(centers: np.ndarray, headings: np.ndarray, length: float, width: float) -> np.ndarray:
    """The four corners (N, 4, 2) of boxes at `centers` (N, 2) facing `headings` (N,)."""
    c, s = np.cos(headings), np.sin(headings)
    forward = np.stack([c, s], axis=-1) * (length / 2)
    side = np.stack([-s, c], axis=-1) * (width / 2)
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64)
    return (
        centers[:, None, :]
        + signs[None, :, :1] * forward[:, None, :]
        + signs[None, :, 1:] * side[:, None, :]
    )


def boxes_overlap(
    centers_a: np.ndarray,
    headings_a: np.ndarray,
    centers_b: np.ndarray,
    headings_b: np.ndarray,
    length: float = CAR_LENGTH,
    width: float = CAR_WIDTH,
) -> np.ndarray:
    """Whether box a[i] overlaps box b[i], for N pairs (bool (N,)); all boxes are
    `length` x `width`."""
    a = corners(np.asarray(centers_a, float), np.asarray(headings_a, float), length, width)
    b = corners(np.asarray(centers_b, float), np.asarray(headings_b, float), length, width)
    overlap = np.ones(len(a), dtype=bool)
    for box in (a, b):
        for edge in (box[:, 1] - box[:, 0], box[:, 3] - box[:, 0]):
            axis = edge / np.maximum(np.linalg.norm(edge, axis=-1, keepdims=True), 1e-12)
            pa = np.einsum("nkd,nd->nk", a, axis)
            pb = np.einsum("nkd,nd->nk", b, axis)
            overlap &= (pa.max(axis=1) >= pb.min(axis=1)) & (pb.max(axis=1) >= pa.min(axis=1))
    return overlap


def path_headings(points: np.ndarray, heading0: float) -> np.ndarray:
    """The heading (T,) along a path of points (T, 2): each step's direction of travel, the
    previous heading (`heading0` first) where the car does not move."""
    points = np.asarray(points, dtype=np.float64)
    headings = np.empty(len(points))
    last = heading0
    for i in range(len(points)):
        step = points[min(i + 1, len(points) - 1)] - points[max(i - 1, 0)]
        if np.hypot(*step) > 0.05:
            last = float(np.arctan2(step[1], step[0]))
        headings[i] = last
    return headings
