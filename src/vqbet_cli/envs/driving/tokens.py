"""The driving observation: typed tokens laid out in one float32 vector.

A driving scene is a mission token, an ego-state token, a trajectory-history token and one
token per detected object (GPT-Driver's object-centric form, which VQ-BeT's driving policy
reads). The environment and the importers give it as one vector, OBS_DIM numbers:

    mission   3   one-hot: left, straight, right
    ego       5   speed (m/s), yaw rate (rad/s), acceleration (m/s^2), heading (rad),
                  steering angle (rad)
    history  16   the ego's (x, y, vx, vy) 0.5, 1.0, 1.5 and 2.0 s ago, in today's ego frame
    location  2   the ego's (x, y) in the map's frame, in metres (zeros where a source has
                  no map: the junction's centre is the origin of the simulator's map)
    objects  MAX_OBJECTS slots of OBJECT_WIDTH numbers, nearest first:
                  presence (1 or 0: an empty slot is all zeros), the class one-hot of the
                  15 CLASSES, position (x, y), velocity (vx, vy), and the positions
                  predicted at the plan's six times (constant velocity), all in the ego frame

The ego frame has x forward and y across, in metres, turned from the map's frame by the
ego's heading: on highway-env's map, whose y points down the screen, +y is the driver's
right (a store keeps one convention; GPT-Driver's samples keep theirs). Policies read the
layout through `models.tokens.TokenEncoder`, which embeds each token type on its own and
masks the empty slots.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MISSIONS = ("left", "straight", "right")
# nuScenes' detection classes as GPT-Driver's preprocessing names them.
CLASSES = (
    "pushable_pullable",
    "car",
    "pedestrian",
    "bicycle",
    "truck",
    "traffic_cone",
    "motorcycle",
    "barrier",
    "bus",
    "bicycle_rack",
    "trailer",
    "construction",
    "debris",
    "animal",
    "emergency",
)
CAR = CLASSES.index("car")
PLAN_STEPS = 6  # waypoints of a plan
PLAN_DT = 0.5  # seconds between waypoints (2 Hz: a plan covers 3 s)
HISTORY_STEPS = 4  # 2 s of ego history at 2 Hz
MISSION_WIDTH = len(MISSIONS)
EGO_WIDTH = 5
HISTORY_WIDTH = 4 * HISTORY_STEPS
LOCATION_WIDTH = 2
OBJECT_WIDTH = 1 + len(CLASSES) + 2 + 2 + 2 * PLAN_STEPS
MAX_OBJECTS = 15
FIXED_WIDTH = MISSION_WIDTH + EGO_WIDTH + HISTORY_WIDTH + LOCATION_WIDTH
OBS_DIM = FIXED_WIDTH + MAX_OBJECTS * OBJECT_WIDTH
ACTION_DIM = 2 * PLAN_STEPS  # (x, y) of each waypoint, in the ego frame


@dataclass(frozen=True)
class TokenLayout:
    """Where each token type sits in an observation vector: the fixed tokens (name, width)
    first, then `max_objects` object slots of `object_width` numbers whose first number is
    the slot's presence."""

    fixed: tuple[tuple[str, int], ...]
    object_width: int
    max_objects: int

    @property
    def fixed_width(self) -> int:
        return sum(width for _, width in self.fixed)

    @property
    def width(self) -> int:
        return self.fixed_width + self.max_objects * self.object_width

    def to_dict(self) -> dict[str, object]:
        return {
            "fixed": [[name, width] for name, width in self.fixed],
            "object_width": self.object_width,
            "max_objects": self.max_objects,
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> TokenLayout:
        fixed = tuple((str(name), int(width)) for name, width in data["fixed"])  # type: ignore[union-attr]
        return cls(fixed, int(data["object_width"]), int(data["max_objects"]))  # type: ignore[arg-type]


LAYOUT = TokenLayout(
    fixed=(
        ("mission", MISSION_WIDTH),
        ("ego", EGO_WIDTH),
        ("history", HISTORY_WIDTH),
        ("location", LOCATION_WIDTH),
    ),
    object_width=OBJECT_WIDTH,
    max_objects=MAX_OBJECTS,
)


def mission_index(name: str) -> int:
    """The index of a mission's name; a ValueError listing the names for any other."""
    if name not in MISSIONS:
        raise ValueError(f"unknown mission {name!r}; one of {', '.join(MISSIONS)}")
    return MISSIONS.index(name)


def rotation(heading: float) -> np.ndarray:
    """The 2x2 matrix that turns world vectors into the frame of a vehicle with `heading`."""
    c, s = np.cos(heading), np.sin(heading)
    return np.array([[c, s], [-s, c]])


def to_ego(points: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """World points (..., 2) in the frame of a vehicle at `origin` with `heading`."""
    return (np.asarray(points, dtype=np.float64) - origin) @ rotation(heading).T


def to_world(points: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """Ego-frame points (..., 2) of a vehicle at `origin` with `heading`, in the world."""
    return np.asarray(points, dtype=np.float64) @ rotation(heading) + origin


def object_token(position: np.ndarray, velocity: np.ndarray, class_index: int = CAR) -> np.ndarray:
    """One object's token (OBJECT_WIDTH,) from its ego-frame position and velocity; its
    future is predicted at constant velocity at the plan's times."""
    token = np.zeros(OBJECT_WIDTH, dtype=np.float64)
    token[0] = 1.0
    token[1 + class_index] = 1.0
    base = 1 + len(CLASSES)
    token[base : base + 2] = position
    token[base + 2 : base + 4] = velocity
    times = PLAN_DT * np.arange(1, PLAN_STEPS + 1)
    token[base + 4 :] = (position[None, :] + times[:, None] * velocity[None, :]).ravel()
    return token


def observation(
    mission: int,
    ego: Sequence[float],
    history: np.ndarray,
    objects: np.ndarray,
    max_objects: int = MAX_OBJECTS,
    location: Sequence[float] = (0.0, 0.0),
) -> np.ndarray:
    """The observation vector (OBS_DIM,) float32: `objects` (K, OBJECT_WIDTH), nearest first,
    fill the first K slots; a ValueError for more than `max_objects`."""
    objects = np.asarray(objects, dtype=np.float64).reshape(-1, OBJECT_WIDTH)
    if len(objects) > max_objects:
        raise ValueError(f"{len(objects)} objects, more than the layout's {max_objects} slots")
    slots = np.zeros((max_objects, OBJECT_WIDTH))
    slots[: len(objects)] = objects
    onehot = np.zeros(MISSION_WIDTH)
    onehot[mission] = 1.0
    parts = [
        onehot,
        np.asarray(ego, dtype=np.float64),
        np.ravel(history),
        np.asarray(location, dtype=np.float64),
        slots.ravel(),
    ]
    return np.concatenate(parts).astype(np.float32)


def mission_of(obs: np.ndarray) -> np.ndarray:
    """The mission index of each observation (..., OBS_DIM)."""
    return np.argmax(np.asarray(obs)[..., :MISSION_WIDTH], axis=-1)


def with_mission(obs: np.ndarray, mission: int | np.ndarray) -> np.ndarray:
    """A copy of observations (..., OBS_DIM) with their mission token set to `mission`
    (one index, or one per observation)."""
    out = np.array(obs, dtype=np.float32, copy=True)
    missions = np.broadcast_to(np.asarray(mission), out.shape[:-1])
    out[..., :MISSION_WIDTH] = np.eye(MISSION_WIDTH, dtype=np.float32)[missions]
    return out


def object_slots(obs: np.ndarray) -> np.ndarray:
    """The object slots (..., MAX_OBJECTS, OBJECT_WIDTH) of observations (..., OBS_DIM)."""
    obs = np.asarray(obs)
    return obs[..., FIXED_WIDTH:].reshape(*obs.shape[:-1], MAX_OBJECTS, OBJECT_WIDTH)


def plan_points(action: np.ndarray) -> np.ndarray:
    """A plan's waypoints (..., PLAN_STEPS, 2) from actions (..., ACTION_DIM)."""
    action = np.asarray(action)
    return action.reshape(*action.shape[:-1], PLAN_STEPS, 2)
