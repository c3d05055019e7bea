"""GPT-Driver's object-centric driving samples (nuScenes planning) as JSON Lines.

nuScenes' own pickles are not read (unpickling runs code from the file): the user writes
GPT-Driver's preprocessed samples out as JSON first. The source is one `.jsonl` file, or a
directory whose `*.jsonl` files are read in sorted name order. Each non-blank line is one
sample, a JSON object:

    scene      string: the samples of one scene, ordered by timestamp, are one episode
    timestamp  number (nuScenes gives microseconds); distinct within a scene
    mission    "left", "straight" or "right"; GPT-Driver's "TURN LEFT", "KEEP FORWARD",
               "TURN RIGHT" (and "forward", "go straight") too, case-insensitive
    ego        {"speed": m/s, "yaw_rate": rad/s, "acceleration": m/s^2, "heading": rad,
                "steering": rad}; other fields are ignored
    history    4 rows [x, y, vx, vy], newest (0.5 s ago) first, in the sample's ego frame
    objects    a list (possibly empty) of {"class": name, "position": [x, y],
               "velocity": [vx, vy], "future": [[x, y] x 6] (optional: without it the
               positions at 0.5 .. 3 s follow at constant velocity)}
    plan       6 points [x, y]: the ground-truth waypoints at 0.5 .. 3 s, ego frame
    location   optional [x, y]: the ego's position in the map's frame (metres); without it
               the location token is zeros, as GPT-Driver's samples carry no map

An object's class is one of `tokens.CLASSES` or a nuScenes category, mapped by prefix
(CLASS_PREFIXES: `vehicle.bus.rigid` is a bus, every `human.pedestrian.*` a pedestrian),
or a nuScenes detection-challenge name (`construction_vehicle`); case-insensitive.

The store gets one episode per scene, in the order scenes first appear: `obs` (T, OBS_DIM)
float32 in `tokens`' layout and `action` (T, ACTION_DIM) float32, the plan's waypoints;
`meta/scene_index` indexes the `scenes` attribute (the store holds numbers only), env
`driving`, fps 2. A sample with more than MAX_OBJECTS objects keeps the nearest ones (by the
norm of their position); objects are written nearest first. Every value is checked before
anything is written: a refusal names the file, the line and the field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import atomic_directory, ensure_writable_target
from vqbet_cli.data.importers import ImportResult, Progress
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.driving import tokens
from vqbet_cli.errors import DataError

FPS = 2.0  # nuScenes' keyframes, one per plan step
FIELDS = ("scene", "timestamp", "mission", "ego", "history", "objects", "plan")
EGO_FIELDS = ("speed", "yaw_rate", "acceleration", "heading", "steering")
MISSION_WORDS = {
    "left": "left",
    "turn left": "left",
    "straight": "straight",
    "forward": "straight",
    "keep forward": "straight",
    "go straight": "straight",
    "right": "right",
    "turn right": "right",
}
# nuScenes category prefixes (a name matches a prefix itself or anything below it).
CLASS_PREFIXES = (
    ("human.pedestrian", "pedestrian"),
    ("animal", "animal"),
    ("movable_object.barrier", "barrier"),
    ("movable_object.debris", "debris"),
    ("movable_object.pushable_pullable", "pushable_pullable"),
    ("movable_object.trafficcone", "traffic_cone"),
    ("static_object.bicycle_rack", "bicycle_rack"),
    ("vehicle.bicycle", "bicycle"),
    ("vehicle.bus", "bus"),
    ("vehicle.car", "car"),
    ("vehicle.construction", "construction"),
    ("vehicle.emergency", "emergency"),
    ("vehicle.motorcycle", "motorcycle"),
    ("vehicle.trailer", "trailer"),
    ("vehicle.truck", "truck"),
)
# The detection challenge's one name that is not already a class.
CLASS_ALIASES = {"construction_vehicle": "construction"}
FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class GptDriverImportResult(ImportResult):
    """An import's result plus lines for the user (`vqbet data import` prints them)."""

    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class _Sample:
    scene: str
    timestamp: float
    where: str  # file:line, for refusals that come after parsing
    obs: np.ndarray  # (OBS_DIM,) float32
    action: np.ndarray  # (ACTION_DIM,) float32
    cut: bool  # had more than MAX_OBJECTS objects


def class_index(name: str) -> int:
    """The index in `tokens.CLASSES` of a class or nuScenes category name; a ValueError for
    any other."""
    key = name.strip().lower()
    key = CLASS_ALIASES.get(key, key)
    if key in tokens.CLASSES:
        return tokens.CLASSES.index(key)
    for prefix, cls in CLASS_PREFIXES:
        if key == prefix or key.startswith(prefix + "."):
            return tokens.CLASSES.index(cls)
    raise ValueError(
        f"unknown class {name!r} (one of {', '.join(tokens.CLASSES)}, or a nuScenes "
        "category such as vehicle.car)"
    )


def mission_name(word: str) -> str:
    """`tokens.MISSIONS`' name for a mission word ("TURN LEFT" -> "left"); a ValueError for
    any other."""
    key = " ".join(word.lower().split())
    if key not in MISSION_WORDS:
        raise ValueError(
            f"unknown mission {word!r} (left, straight, right, or TURN LEFT, KEEP FORWARD, "
            "TURN RIGHT)"
        )
    return MISSION_WORDS[key]


def import_gpt_driver(
    source: Path,
    dest: Path,
    *,
    force: bool = False,
    env: str | None = None,
    progress: Progress | None = None,
) -> GptDriverImportResult:
    """GPT-Driver samples (a `.jsonl` file or a directory of them) into an episode store of
    driving tokens; `env` is the environment recorded (default `driving`)."""
    dest, source = Path(dest), Path(source)
    ensure_writable_target(dest, force)
    files = _source_files(source)
    samples = [sample for path in files for sample in _read_file(path)]
    if not samples:
        raise DataError(
            f"{source}: holds no samples (one JSON object per line); nothing was written"
        )
    scenes = _episodes(samples)
    cut = sum(sample.cut for sample in samples)
    names = list(scenes)
    with atomic_directory(dest, force=force) as tmp:
        out = EpisodeStore.create(
            tmp,
            env=env or "driving",
            fps=FPS,
            obs_keys=["obs"],
            action_keys=["action"],
            attrs={
                "source": {
                    "format": "gpt-driver",
                    "path": str(source.resolve()),
                    "files": [path.name for path in files],
                    "samples": len(samples),
                    "samples_over_max_objects": cut,
                },
                "scenes": names,
            },
        )
        for index, name in enumerate(names):
            episode = scenes[name]
            out.append_episode(
                {
                    "obs": np.stack([sample.obs for sample in episode]),
                    "action": np.stack([sample.action for sample in episode]),
                },
                {"scene_index": np.int64(index)},
            )
            if progress:
                progress(index + 1, len(names))
        out.close()
        result = GptDriverImportResult(dest, out.n_episodes, out.n_steps, out.keys, _notes(cut))
    return result


def _notes(cut: int) -> tuple[str, ...]:
    if not cut:
        return ()
    had = "sample had" if cut == 1 else "samples had"
    limit = tokens.MAX_OBJECTS
    return (f"{cut} {had} more than {limit} objects: the {limit} nearest kept",)


def _source_files(source: Path) -> list[Path]:
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix == ".jsonl" and p.is_file())
        if not files:
            raise DataError(f"{source}: holds no .jsonl files; nothing was written")
        return files
    if not source.is_file():
        raise DataError(f"{source}: no such file or directory")
    return [source]


def _episodes(samples: Sequence[_Sample]) -> dict[str, list[_Sample]]:
    """Samples grouped by scene (in the order scenes first appear), each in time order."""
    scenes: dict[str, list[_Sample]] = {}
    for sample in samples:
        scenes.setdefault(sample.scene, []).append(sample)
    for name, episode in scenes.items():
        episode.sort(key=lambda sample: sample.timestamp)  # stable: ties keep file order
        for before, after in zip(episode, episode[1:], strict=False):
            if after.timestamp <= before.timestamp:
                raise DataError(
                    f"{after.where}: timestamp: {_number_text(after.timestamp)} repeats the "
                    f"one at {before.where} in scene {name!r} (a scene's timestamps must be "
                    "strictly increasing); nothing was written"
                )
    return scenes


def _number_text(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(value)


def _read_file(path: Path) -> list[_Sample]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text ({exc.reason}); nothing was written") from exc
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from exc
    samples = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            samples.append(_Reader(f"{path}:{number}").sample(line))
    return samples


class _Reader:
    """Checks one line's fields, refusing the first problem with the line's place."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, field: str, problem: str) -> DataError:
        return DataError(f"{self.where}: {field}: {problem}; nothing was written")

    def sample(self, line: str) -> _Sample:
        try:
            data = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DataError(
                f"{self.where}: invalid JSON ({exc.msg} at column {exc.colno}); nothing was written"
            ) from None
        if not isinstance(data, dict):
            raise DataError(
                f"{self.where}: a sample must be a JSON object, is {_kind(data)}; "
                "nothing was written"
            )
        for field in FIELDS:
            if field not in data:
                raise DataError(
                    f"{self.where}: no '{field}' (a sample needs {', '.join(FIELDS)}); "
                    "nothing was written"
                )
        scene = data["scene"]
        if not isinstance(scene, str) or not scene:
            raise self.fail("scene", f"must be a non-empty string, is {_kind(scene)}")
        timestamp = self.number(data["timestamp"], "timestamp", limit=math.inf)
        mission = data["mission"]
        if not isinstance(mission, str):
            raise self.fail("mission", f"must be a string, is {_kind(mission)}")
        try:
            mission_index = tokens.mission_index(mission_name(mission))
        except ValueError as exc:
            raise self.fail("mission", str(exc)) from None
        ego = self.ego(data["ego"])
        history = self.points(data["history"], "history", tokens.HISTORY_STEPS, 4)
        plan = self.points(data["plan"], "plan", tokens.PLAN_STEPS, 2)
        objects, cut = self.objects(data["objects"])
        location = (0.0, 0.0)
        if data.get("location") is not None:
            location = tuple(self.vector(data["location"], "location", 2))
        obs = tokens.observation(mission_index, ego, history, objects, location=location)
        if not np.isfinite(obs).all():  # a constant-velocity future beyond float32's range
            raise self.fail("objects", "predicted positions beyond float32's range")
        action = plan.ravel().astype(np.float32)
        return _Sample(scene, timestamp, self.where, obs, action, cut)

    def ego(self, ego: Any) -> list[float]:
        if not isinstance(ego, dict):
            raise self.fail("ego", f"must be an object, is {_kind(ego)}")
        missing = [name for name in EGO_FIELDS if name not in ego]
        if missing:
            raise self.fail("ego", f"no '{missing[0]}' (ego needs {', '.join(EGO_FIELDS)})")
        return [self.number(ego[name], f"ego.{name}") for name in EGO_FIELDS]

    def objects(self, objects: Any) -> tuple[np.ndarray, bool]:
        """The object tokens (K, OBJECT_WIDTH), nearest first and at most MAX_OBJECTS, and
        whether any were left out."""
        if not isinstance(objects, list):
            raise self.fail("objects", f"must be a list, is {_kind(objects)}")
        rows = [self.object(item, f"objects[{i}]") for i, item in enumerate(objects)]
        if not rows:
            return np.zeros((0, tokens.OBJECT_WIDTH)), False
        table = np.stack(rows)
        base = 1 + len(tokens.CLASSES)
        distance = np.hypot(table[:, base], table[:, base + 1])
        nearest = np.argsort(distance, kind="stable")[: tokens.MAX_OBJECTS]
        return table[nearest], len(rows) > tokens.MAX_OBJECTS

    def object(self, item: Any, field: str) -> np.ndarray:
        if not isinstance(item, dict):
            raise self.fail(field, f"must be an object, is {_kind(item)}")
        for name in ("class", "position", "velocity"):
            if name not in item:
                raise self.fail(field, f"no '{name}' (an object needs class, position, velocity)")
        name = item["class"]
        if not isinstance(name, str):
            raise self.fail(f"{field}.class", f"must be a string, is {_kind(name)}")
        try:
            cls = class_index(name)
        except ValueError as exc:
            raise self.fail(f"{field}.class", str(exc)) from None
        position = self.vector(item["position"], f"{field}.position", 2)
        velocity = self.vector(item["velocity"], f"{field}.velocity", 2)
        token = tokens.object_token(position, velocity, cls)
        future = item.get("future")
        if future is not None:
            points = self.points(future, f"{field}.future", tokens.PLAN_STEPS, 2)
            token[1 + len(tokens.CLASSES) + 4 :] = points.ravel()
        return token

    def points(self, value: Any, field: str, rows: int, width: int) -> np.ndarray:
        shape = f"{rows} rows of {width} numbers" if width > 2 else f"{rows} [x, y] points"
        if not isinstance(value, list) or len(value) != rows:
            got = f"has {len(value)}" if isinstance(value, list) else f"is {_kind(value)}"
            raise self.fail(field, f"must be {shape}, {got}")
        return np.stack([self.vector(row, f"{field}[{i}]", width) for i, row in enumerate(value)])

    def vector(self, value: Any, field: str, width: int) -> np.ndarray:
        if not isinstance(value, list) or len(value) != width:
            got = f"has {len(value)}" if isinstance(value, list) else f"is {_kind(value)}"
            raise self.fail(field, f"must be {width} numbers, {got}")
        return np.array([self.number(v, f"{field}[{i}]") for i, v in enumerate(value)])

    def number(self, value: Any, field: str, limit: float = FLOAT32_MAX) -> float:
        # bool is an int to Python, but `true` is no coordinate.
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"must be a number, is {_kind(value)}")
        try:
            number = float(value)
        except OverflowError:  # an integer too large for a float
            number = math.inf
        # Python's json reads NaN, Infinity and 1e999 as floats: named as JSON writes them.
        if isinstance(value, int) and not math.isfinite(number):
            raise self.fail(field, "holds an integer beyond a float's range")
        if math.isnan(number):
            raise self.fail(field, "holds NaN, not a finite number")
        if math.isinf(number):
            sign = "-" if number < 0 else ""
            raise self.fail(field, f"holds {sign}Infinity, not a finite number")
        if abs(number) > limit:
            raise self.fail(field, f"{value!r} is beyond float32's range")
        return number


def _kind(value: Any) -> str:
    names: Mapping[type, str] = {
        dict: "an object",
        list: "a list",
        str: "a string",
        bool: "a boolean",
        int: "a number",
        float: "a number",
        type(None): "null",
    }
    return names.get(type(value), type(value).__name__)
