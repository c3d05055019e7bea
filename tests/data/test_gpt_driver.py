"""`vqbet data import --format gpt-driver`: GPT-Driver's JSON Lines samples into driving
tokens, on files the tests write."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vqbet_cli.data.gpt_driver import class_index, import_gpt_driver, mission_name
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.envs.driving import tokens
from vqbet_cli.envs.registry import get_importer
from vqbet_cli.errors import DataError

BASE = 1 + len(tokens.CLASSES)  # where an object token's position starts


def sample(scene: str = "scene-0001", timestamp: int = 0, **fields: Any) -> dict[str, Any]:
    """One valid sample; `fields` replace its defaults."""
    data: dict[str, Any] = {
        "scene": scene,
        "timestamp": timestamp,
        "mission": "straight",
        "ego": {
            "speed": 5.0,
            "yaw_rate": 0.0,
            "acceleration": 0.0,
            "heading": 0.0,
            "steering": 0.0,
        },
        "history": [[-2.5 * (i + 1), 0.0, 5.0, 0.0] for i in range(4)],
        "objects": [{"class": "car", "position": [10.0, 3.0], "velocity": [1.0, 0.0]}],
        "plan": [[2.5 * (i + 1), 0.0] for i in range(6)],
    }
    data.update(fields)
    return data


def write_jsonl(path: Path, samples: list[Any], blank: bool = False) -> Path:
    """Samples one a line (NaN and Infinity as Python's json writes them)."""
    lines = [s if isinstance(s, str) else json.dumps(s) for s in samples]
    path.write_text("\n".join(lines) + ("\n\n" if blank else "\n"))
    return path


def read_store(path: Path) -> tuple[EpisodeStore, np.ndarray, np.ndarray]:
    store = EpisodeStore.open(path)
    return store, store.read("obs"), store.read("action")


# ----- values ---------------------------------------------------------------------------------


def test_a_samples_tokens_land_in_their_numbers(tmp_path: Path) -> None:
    ego = {"speed": 4.5, "yaw_rate": 0.1, "acceleration": -0.5, "heading": 0.2, "steering": 0.03}
    history = [
        [-2.0, 0.1, 4.0, 0.2],
        [-4.1, 0.3, 4.1, 0.1],
        [-6.0, 0.4, 3.9, 0.0],
        [-8.2, 0.5, 4.2, -0.1],
    ]
    far_future = [[20.0 + i, -5.0 - i] for i in range(6)]
    objects = [
        # Given far first: the store writes the nearest first.
        {"class": "truck", "position": [20.0, -5.0], "velocity": [2.0, -2.0], "future": far_future},
        {"class": "pedestrian", "position": [3.0, 4.0], "velocity": [0.5, 1.0]},
    ]
    plan = [[1.0 + i, 0.1 * i] for i in range(6)]
    src = write_jsonl(
        tmp_path / "s.jsonl",
        [sample(mission="left", ego=ego, history=history, objects=objects, plan=plan)],
    )
    result = import_gpt_driver(src, tmp_path / "out.zarr")
    assert (result.episodes, result.steps, result.notes) == (1, 1, ())
    assert result.keys == ["action", "obs"]
    store, obs, action = read_store(tmp_path / "out.zarr")
    assert obs.shape == (1, tokens.OBS_DIM) and obs.dtype == np.float32
    assert action.shape == (1, tokens.ACTION_DIM) and action.dtype == np.float32
    row = obs[0].astype(np.float64)
    np.testing.assert_array_equal(row[:3], [1, 0, 0])
    np.testing.assert_allclose(row[3:8], [4.5, 0.1, -0.5, 0.2, 0.03], rtol=1e-6)
    np.testing.assert_allclose(row[8:24], np.ravel(history), rtol=1e-6)
    np.testing.assert_array_equal(row[24:26], [0.0, 0.0])  # no location given: no map
    slots = tokens.object_slots(obs)[0].astype(np.float64)
    near, far = slots[0], slots[1]
    assert near[0] == far[0] == 1.0
    assert np.flatnonzero(near[1:BASE]).tolist() == [tokens.CLASSES.index("pedestrian")]
    assert np.flatnonzero(far[1:BASE]).tolist() == [tokens.CLASSES.index("truck")]
    np.testing.assert_allclose(near[BASE : BASE + 4], [3.0, 4.0, 0.5, 1.0])
    times = 0.5 * np.arange(1, 7)
    constant = np.stack([3.0 + 0.5 * times, 4.0 + 1.0 * times], axis=1)
    np.testing.assert_allclose(near[BASE + 4 :], constant.ravel(), rtol=1e-6)
    np.testing.assert_allclose(far[BASE : BASE + 4], [20.0, -5.0, 2.0, -2.0])
    np.testing.assert_allclose(far[BASE + 4 :], np.ravel(far_future))  # the given future
    assert not slots[2:].any()  # empty slots are all zeros
    np.testing.assert_allclose(action[0], np.ravel(plan), rtol=1e-6)
    assert (store.env, store.fps) == ("driving", 2.0)
    assert store.attrs["scenes"] == ["scene-0001"]
    assert store.meta("scene_index").tolist() == [0]
    assert store.attrs["source"]["format"] == "gpt-driver"
    assert validate_store(tmp_path / "out.zarr") == []


def test_episodes_are_scenes_in_time_order(tmp_path: Path) -> None:
    # Two files of interleaved, shuffled scenes; each sample's speed is its timestamp.
    def at(scene: str, t: int) -> dict[str, Any]:
        ego = {
            "speed": float(t),
            "yaw_rate": 0.0,
            "acceleration": 0.0,
            "heading": 0.0,
            "steering": 0.0,
        }
        return sample(scene, 1_533_151_603_000_000 + t * 500_000, ego=ego)

    folder = tmp_path / "samples"
    folder.mkdir()
    write_jsonl(folder / "b.jsonl", [at("scene-0002", 1), at("scene-0001", 4)])
    write_jsonl(
        folder / "a.jsonl",
        [at("scene-0002", 3), at("scene-0001", 2), at("scene-0002", 0)],
        blank=True,
    )
    (folder / "notes.txt").write_text("not a sample\n")  # only *.jsonl files are read
    result = import_gpt_driver(folder, tmp_path / "out.zarr")
    assert (result.episodes, result.steps) == (2, 5)
    store, obs, _ = read_store(tmp_path / "out.zarr")
    # a.jsonl is read first: scene-0002 appears first.
    assert store.attrs["scenes"] == ["scene-0002", "scene-0001"]
    assert store.meta("scene_index").tolist() == [0, 1]
    assert store.lengths.tolist() == [3, 2]
    assert obs[:, 3].tolist() == [0.0, 1.0, 3.0, 2.0, 4.0]


@pytest.mark.parametrize(
    ("word", "mission"),
    [
        ("TURN LEFT", "left"),
        ("keep forward", "straight"),
        ("Turn  Right", "right"),
        ("straight", "straight"),
        ("FORWARD", "straight"),
        ("right", "right"),
    ],
)
def test_gpt_drivers_mission_words(word: str, mission: str, tmp_path: Path) -> None:
    assert mission_name(word) == mission
    src = write_jsonl(tmp_path / "s.jsonl", [sample(mission=word)])
    import_gpt_driver(src, tmp_path / "out.zarr")
    _, obs, _ = read_store(tmp_path / "out.zarr")
    assert tokens.mission_of(obs).tolist() == [tokens.MISSIONS.index(mission)]


@pytest.mark.parametrize(
    ("name", "cls"),
    [
        ("vehicle.car", "car"),
        ("human.pedestrian.adult", "pedestrian"),
        ("human.pedestrian.construction_worker", "pedestrian"),
        ("vehicle.bus.rigid", "bus"),
        ("vehicle.bus.bendy", "bus"),
        ("vehicle.emergency.police", "emergency"),
        ("vehicle.construction", "construction"),
        ("construction_vehicle", "construction"),
        ("movable_object.trafficcone", "traffic_cone"),
        ("movable_object.pushable_pullable", "pushable_pullable"),
        ("static_object.bicycle_rack", "bicycle_rack"),
        ("animal", "animal"),
        ("TRUCK", "truck"),
        ("traffic_cone", "traffic_cone"),
    ],
)
def test_nuscenes_class_names(name: str, cls: str) -> None:
    assert tokens.CLASSES[class_index(name)] == cls


def test_nuscenes_classes_reach_the_store(tmp_path: Path) -> None:
    objects = [
        {"class": "vehicle.motorcycle", "position": [5.0, 0.0], "velocity": [0.0, 0.0]},
        {"class": "human.pedestrian.child", "position": [6.0, 0.0], "velocity": [0.0, 0.0]},
    ]
    src = write_jsonl(tmp_path / "s.jsonl", [sample(objects=objects)])
    import_gpt_driver(src, tmp_path / "out.zarr")
    _, obs, _ = read_store(tmp_path / "out.zarr")
    slots = tokens.object_slots(obs)[0]
    found = [tokens.CLASSES[int(np.argmax(slot[1:BASE]))] for slot in slots[:2]]
    assert found == ["motorcycle", "pedestrian"]


def test_more_than_15_objects_keep_the_nearest_and_say_so(cli, tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    distances = rng.permutation(np.arange(1, 21)).astype(float)  # 20 objects, shuffled
    crowded = [
        {"class": "car", "position": [d * 0.6, -d * 0.8], "velocity": [0.0, 1.0]} for d in distances
    ]
    samples = [
        sample(timestamp=0, objects=crowded),
        sample(timestamp=1, objects=crowded[:15]),
        sample(timestamp=2, objects=crowded),
    ]
    src = write_jsonl(tmp_path / "s.jsonl", samples)
    dest = tmp_path / "out.zarr"
    result = cli("data", "import", src, "--format", "gpt-driver", "--out", dest)
    assert result.code == 0, result.stderr
    assert "1 episodes, 3 steps" in result.stdout
    assert "2 samples had more than 15 objects: the 15 nearest kept" in result.stdout
    store, obs, _ = read_store(dest)
    assert store.attrs["source"]["samples_over_max_objects"] == 2
    slots = tokens.object_slots(obs)
    kept = np.hypot(slots[0, :, BASE], slots[0, :, BASE + 1])
    np.testing.assert_allclose(kept, np.arange(1, 16), rtol=1e-6)  # the nearest, in order
    fifteen = np.hypot(slots[1, :, BASE], slots[1, :, BASE + 1])
    np.testing.assert_allclose(fifteen, np.sort(distances[:15]), rtol=1e-6)
    one = write_jsonl(tmp_path / "one.jsonl", [sample(objects=crowded)])
    assert import_gpt_driver(one, tmp_path / "one.zarr").notes == (
        "1 sample had more than 15 objects: the 15 nearest kept",
    )


def test_registered_and_env_recorded(tmp_path: Path) -> None:
    src = write_jsonl(tmp_path / "s.jsonl", [sample(objects=[])])
    result = get_importer("gpt-driver")(src, tmp_path / "out.zarr", env="driving-nuscenes")
    assert result.episodes == 1
    store, obs, _ = read_store(tmp_path / "out.zarr")
    assert store.env == "driving-nuscenes"
    assert not tokens.object_slots(obs).any()  # no objects: every slot empty


# ----- refusals -------------------------------------------------------------------------------


def _without(field: str) -> Callable[[dict[str, Any]], None]:
    return lambda s: s.pop(field)


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """Set a field by a dotted path of keys and list indices ("objects.0.velocity.1")."""

    def change(s: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = s
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node[part]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return change


def _drop_ego_field(s: dict[str, Any]) -> None:
    s["ego"].pop("steering")


REFUSALS = {
    "no ego": (_without("ego"), "no 'ego' (a sample needs"),
    "no history": (_without("history"), "no 'history'"),
    "no plan": (_without("plan"), "no 'plan'"),
    "no objects": (_without("objects"), "no 'objects'"),
    "plan of 5 points": (_set("plan", [[1.0, 0.0]] * 5), "plan: must be 6 [x, y] points, has 5"),
    "history of 3 rows": (_set("history", [[0.0] * 4] * 3), "history: must be 4 rows"),
    "history row of 3": (_set("history.1", [0.0] * 3), "history[1]: must be 4 numbers, has 3"),
    "ego without steering": (_drop_ego_field, "ego: no 'steering'"),
    "future of 5 points": (_set("objects.0.future", [[0.0, 0.0]] * 5), "objects[0].future"),
    "object without class": (
        _set("objects.0", {"position": [0, 0], "velocity": [0, 0]}),
        "objects[0]: no 'class'",
    ),
    "unknown class": (
        _set("objects.0.class", "vehicle.spaceship"),
        "objects[0].class: unknown class 'vehicle.spaceship'",
    ),
    "unknown mission": (_set("mission", "U-TURN"), "mission: unknown mission 'U-TURN'"),
    "NaN in history": (_set("history.2.3", float("nan")), "history[2][3]: holds NaN"),
    "Infinity in plan": (_set("plan.5.0", float("inf")), "plan[5][0]: holds Infinity"),
    "NaN in a velocity": (
        _set("objects.0.velocity.1", float("nan")),
        "objects[0].velocity[1]: holds NaN",
    ),
    "-Infinity in ego": (_set("ego.speed", float("-inf")), "ego.speed: holds -Infinity"),
    "beyond float32": (_set("ego.heading", 1e300), "ego.heading: 1e+300 is beyond float32"),
    "text for a number": (_set("ego.speed", "fast"), "ego.speed: must be a number, is a string"),
    "boolean for a number": (_set("plan.0.1", True), "plan[0][1]: must be a number"),
    "scene not a string": (_set("scene", 103), "scene: must be a non-empty string"),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_each_refusal_is_one_line_naming_file_line_and_field(
    case: str, cli, tmp_path: Path
) -> None:
    change, expected = REFUSALS[case]
    bad = sample(timestamp=1)
    change(bad)
    src = write_jsonl(tmp_path / "s.jsonl", [sample(timestamp=0), bad, sample(timestamp=2)])
    _assert_refused(cli, tmp_path, src, f"{src}:2: ", expected)


def test_invalid_json_is_refused_with_its_line(cli, tmp_path: Path) -> None:
    src = write_jsonl(tmp_path / "s.jsonl", [sample(), '{"scene": "scene-1", "timestamp": '])
    _assert_refused(cli, tmp_path, src, f"{src}:2: invalid JSON", "at column")
    src = write_jsonl(tmp_path / "s.jsonl", [sample(), "[1, 2]"])
    _assert_refused(cli, tmp_path, src, f"{src}:2: ", "a sample must be a JSON object")


def test_repeated_timestamps_in_a_scene_are_refused(cli, tmp_path: Path) -> None:
    samples = [
        sample(timestamp=5),
        sample("scene-0002", 5),
        sample(timestamp=7),
        sample(timestamp=5),
    ]
    src = write_jsonl(tmp_path / "s.jsonl", samples)
    _assert_refused(
        cli,
        tmp_path,
        src,
        f"{src}:4: timestamp: 5 repeats the one at {src}:1",
        "strictly increasing",
    )


def test_missing_and_empty_sources_are_refused(cli, tmp_path: Path) -> None:
    _assert_refused(cli, tmp_path, tmp_path / "none.jsonl", "none.jsonl", "no such file")
    empty = write_jsonl(tmp_path / "empty.jsonl", [], blank=True)
    _assert_refused(cli, tmp_path, empty, str(empty), "holds no samples")
    folder = tmp_path / "folder"
    folder.mkdir()
    _assert_refused(cli, tmp_path, folder, str(folder), "holds no .jsonl files")
    write_jsonl(folder / "a.jsonl", [], blank=True)
    _assert_refused(cli, tmp_path, folder, str(folder), "holds no samples")


def test_a_refusal_keeps_an_existing_store(tmp_path: Path) -> None:
    dest = tmp_path / "out.zarr"
    import_gpt_driver(write_jsonl(tmp_path / "good.jsonl", [sample()]), dest)
    before = EpisodeStore.open(dest).fingerprint()
    bad = write_jsonl(tmp_path / "bad.jsonl", [sample(), sample(timestamp=1, plan=[])])
    with pytest.raises(DataError, match="bad.jsonl:2: plan"):
        import_gpt_driver(bad, dest, force=True)
    assert EpisodeStore.open(dest).fingerprint() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.jsonl", "good.jsonl", "out.zarr"]


def _assert_refused(cli, tmp_path: Path, src: Path, start: str, expected: str) -> None:
    """The CLI refuses `src` in one `error:` line holding `start` and `expected`, and
    writes nothing."""
    before = sorted(p.name for p in tmp_path.iterdir())
    dest = tmp_path / "out.zarr"
    result = cli("data", "import", src, "--format", "gpt-driver", "--out", dest)
    assert result.code == 3, result.stderr
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1, result.stderr
    assert start in result.stderr and expected in result.stderr, result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    assert not dest.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_given_location_fills_the_location_token(tmp_path: Path) -> None:
    src = write_jsonl(tmp_path / "s.jsonl", [sample(location=[12.5, -3.0])])
    import_gpt_driver(src, tmp_path / "out.zarr")
    _, obs, _ = read_store(tmp_path / "out.zarr")
    np.testing.assert_allclose(obs[0, 24:26], [12.5, -3.0])
