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

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from vqbet_cli.envs.pusht.geometry import (
    AGENT_RADIUS,
    GOAL_POSE,
    WALL_RADIUS,
    WALL_SEGMENTS,
    t_parts_world,
)
from vqbet_cli.envs.raster import Canvas, capsule_mask, circle_mask, convex_mask, sub_box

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


def _draw_t(
    canvas: Canvas,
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
        rows, cols = sub_box(poly.min(axis=0), poly.max(axis=0), xs, ys)
        body[rows, cols] |= convex_mask(poly, xs[cols], ys[rows])
    layers = [(body, fill)]
    if outline is not None:
        # Every polygon edge gets a fat line, the bar/stem seam included, as in the demos.
        rim = np.zeros_like(body)
        for poly in polys:
            for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
                lo, hi = np.minimum(a, b) - OUTLINE_RADIUS, np.maximum(a, b) + OUTLINE_RADIUS
                rows, cols = sub_box(lo, hi, xs, ys)
                rim[rows, cols] |= capsule_mask(a, b, OUTLINE_RADIUS, xs[cols], ys[rows])
        layers.append((rim, outline))
    canvas.blend(box, layers)


def _draw_agent(canvas: Canvas, centre: np.ndarray) -> None:
    found = canvas.region(centre - AGENT_RADIUS, centre + AGENT_RADIUS)
    if found is None:
        return
    box, xs, ys = found
    canvas.blend(
        box,
        [
            (circle_mask(centre, AGENT_RADIUS, xs, ys), AGENT_COLOR),
            (circle_mask(centre, AGENT_RADIUS - AGENT_RIM, xs, ys), AGENT_FILL_COLOR),
        ],
    )


def _draw_walls(canvas: Canvas) -> None:
    for segment in WALL_SEGMENTS:
        a, b = np.asarray(segment) + PIXEL_OFFSET
        found = canvas.region(np.minimum(a, b) - WALL_RADIUS, np.maximum(a, b) + WALL_RADIUS)
        if found is not None:
            box, xs, ys = found
            canvas.blend(box, [(capsule_mask(a, b, WALL_RADIUS, xs, ys), WALL_COLOR)])


def _shifted(pose: Sequence[float]) -> tuple[float, float, float]:
    x, y, angle = (float(v) for v in pose)
    return x + PIXEL_OFFSET, y + PIXEL_OFFSET, angle


@lru_cache(maxsize=4)
def _background(size: int, supersample: int, goal_pose: tuple[float, float, float]) -> np.ndarray:
    """The goal and the walls, which every frame starts from (drawn first, never moving)."""
    canvas = Canvas(size, supersample)
    _draw_t(canvas, _shifted(goal_pose), GOAL_COLOR, None)
    _draw_walls(canvas)
    canvas.img.setflags(write=False)  # shared between calls through the cache
    return canvas.img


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
    canvas = Canvas(int(size), int(supersample))
    # Copying the cached goal and walls gives the same pixels as drawing them, at half the cost.
    canvas.img = _background(int(size), int(supersample), tuple(map(float, goal_pose))).copy()
    _draw_t(canvas, _shifted(block_pose), BLOCK_FILL_COLOR, BLOCK_COLOR)
    _draw_agent(canvas, np.asarray(agent_pos, dtype=np.float64)[:2] + PIXEL_OFFSET)
    return np.rint(canvas.img).clip(0, 255).astype(np.uint8)
