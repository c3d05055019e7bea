"""PushT's fixed geometry, shared by the physics, the keypoints and the renderer.

World units are pixels of the 512 x 512 scene, y pointing down (image rows).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

WORLD_SIZE = 512.0
AGENT_RADIUS = 15.0
GOAL_POSE = (256.0, 256.0, math.pi / 4)
# Four static segments of radius 2 along the border, in the original's order and direction.
WALL_SEGMENTS = (
    ((5.0, 506.0), (5.0, 5.0)),
    ((5.0, 5.0), (506.0, 5.0)),
    ((506.0, 5.0), (506.0, 506.0)),
    ((5.0, 506.0), (506.0, 506.0)),
)
WALL_RADIUS = 2.0

# The T in its body frame (scale 30): a 120 x 30 bar and a 30 x 90 stem below it (+y).
T_BAR = ((-60.0, 30.0), (60.0, 30.0), (60.0, 0.0), (-60.0, 0.0))
T_STEM = ((-15.0, 30.0), (-15.0, 120.0), (15.0, 120.0), (15.0, 30.0))

# The 9 keypoints of the demos' `keypoint` array, fixed in the block's body frame (pixels).
# Fitted from the recorded states and keypoints (median residual 0.02 px).
T_KEYPOINTS = np.array(
    [
        (9.269, 90.023), (-60.992, -1.187), (60.907, -1.393),
        (-0.270, 25.544), (-14.064, 122.811), (39.000, 32.861),
        (-39.955, 32.734), (-16.822, 62.872), (23.541, -1.700),
    ],
    dtype=np.float64,
)  # fmt: skip


def rotation(angle: float) -> np.ndarray:
    """2 x 2 matrix turning body-frame vectors into world vectors."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def t_parts_world(pose: Sequence[float]) -> list[np.ndarray]:
    """World vertices (4, 2) of the T's bar and stem at a body pose (x, y, angle)."""
    x, y, angle = (float(v) for v in pose)
    rot = rotation(angle)
    return [np.asarray(part) @ rot.T + (x, y) for part in (T_BAR, T_STEM)]
