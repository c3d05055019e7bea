"""Commanded goals: drawn from a store's episodes by seed, written and read back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.goals import commanded_observations
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.errors import DataError, UsageError
from vqbet_cli.evaluate.goals import draw_goals, read_goals, write_goals


def make_goal_store(path: Path, episodes: int = 5) -> Path:
    """PushT-shaped episodes whose observations and states name their episode and step."""
    with EpisodeStore.create(path, env="pusht", fps=10, obs_keys=["obs"]) as store:
        for e in range(episodes):
            length = 4 + e
            steps = np.arange(length, dtype=np.float32)[:, None]
            obs = np.hstack([np.full((length, 1), e), steps, np.zeros((length, 18))])
            state = np.hstack([np.zeros((length, 2)), 100 + 10 * e + steps, steps, 0.1 * steps])
            store.append_episode(
                {
                    "obs": obs.astype(np.float32),
                    "action": np.zeros((length, 2), np.float32),
                    "state": state.astype(np.float32),
                }
            )
    return path


def test_final_observations_pad_a_short_episode_at_its_start() -> None:
    obs = np.arange(6, dtype=np.float32).reshape(3, 2)
    np.testing.assert_array_equal(commanded_observations(obs, 2), obs[1:])
    np.testing.assert_array_equal(commanded_observations(obs, 4), obs[[0, 0, 1, 2]])


def test_each_seed_draws_its_own_episode_whatever_the_other_seeds(tmp_path: Path) -> None:
    store = make_goal_store(tmp_path / "g.zarr")
    goals = draw_goals(store, "pusht", 2, [10, 11, 12, 13])
    assert [g.seed for g in goals] == [10, 11, 12, 13]
    alone = draw_goals(store, "pusht", 2, [12])[0]
    assert alone.source == goals[2].source
    np.testing.assert_array_equal(alone.observations, goals[2].observations)
    for goal in goals:
        episode = goal.source["episode"]
        length = 4 + episode
        # The episode's last two observations, and the block pose where it ended.
        np.testing.assert_array_equal(goal.observations[:, 0], [episode, episode])
        np.testing.assert_array_equal(goal.observations[:, 1], [length - 2, length - 1])
        last = length - 1
        assert goal.command["goal_pose"] == pytest.approx(
            [100 + 10 * episode + last, last, 0.1 * last]
        )
    # Restricted to some episodes (a held-out split), only those are drawn.
    held = draw_goals(store, "pusht", 2, range(40), episodes=[1, 3])
    assert {g.source["episode"] for g in held} == {1, 3}


def test_goals_are_refused_where_they_cannot_be_drawn(tmp_path: Path) -> None:
    store = make_goal_store(tmp_path / "g.zarr")
    with pytest.raises(UsageError, match="pusht-image takes no commanded goals"):
        draw_goals(store, "pusht-image", 2, [0])
    bare = tmp_path / "bare.zarr"
    with EpisodeStore.create(bare, env="pusht", fps=10, obs_keys=["obs"]) as writer:
        writer.append_episode({"obs": np.zeros((3, 20), np.float32), "action": np.zeros((3, 2))})
    with pytest.raises(DataError, match="no key state"):
        draw_goals(bare, "pusht", 2, [0])


def test_a_goals_file_round_trips_and_is_checked(tmp_path: Path) -> None:
    store = make_goal_store(tmp_path / "g.zarr")
    goals = draw_goals(store, "pusht", 2, [0, 1, 2])
    path = tmp_path / "goals.json"
    write_goals(path, "pusht", goals)
    back = read_goals(path, "pusht", 2, 20, [2, 0])
    assert [g.seed for g in back] == [2, 0]
    assert back[0].command == goals[2].command and back[0].source == goals[2].source
    np.testing.assert_array_equal(back[1].observations, goals[0].observations)

    def refused(payload: object, match: str, **where: object) -> None:
        path.write_text(json.dumps(payload) if not isinstance(payload, str) else payload)
        kwargs = {"env": "pusht", "window": 2, "obs_dim": 20, "seeds": [0]} | where
        with pytest.raises(UsageError, match=match):
            read_goals(path, **kwargs)

    good = json.loads(json.dumps({"format": "vqbet-goals", "env": "pusht", "goals": []}))
    entry = {"seed": 0, "command": {"goal_pose": [1, 2, 3]}, "observations": [0.0] * 20}
    # One observation is repeated over the goal window.
    (one,) = read_goals(_write(path, good, [entry]), "pusht", 2, 20, [0])
    assert one.observations.shape == (2, 20)
    refused("{", "not a goals file")
    refused({"goals": []}, "not a goals file")
    refused(good | {"env": "blockpush"}, "goals for blockpush, not pusht")
    refused(good | {"goals": [entry]}, "no goal for episode seed 1", seeds=[0, 1])
    refused(good | {"goals": [entry | {"observations": [0.0] * 19}]}, r"shape \(19,\)")
    refused(good | {"goals": [entry | {"observations": [[0.0] * 20] * 3}]}, r"takes \(2, 20\)")
    refused(good | {"goals": [entry | {"observations": [float("nan")] * 20}]}, "NaN")
    refused(good | {"goals": [entry | {"command": {"pose": [1, 2, 3]}}]}, "goals take goal_pose")
    refused(good | {"goals": [{"seed": 0}]}, "each goal needs a seed, a command")
    with pytest.raises(UsageError, match="no such goals file"):
        read_goals(tmp_path / "none.json", "pusht", 2, 20, [0])


def _write(path: Path, payload: dict, goals: list) -> Path:
    path.write_text(json.dumps(payload | {"goals": goals}))
    return path


def test_kitchen_goals_come_only_from_demos_that_did_four_tasks(tmp_path: Path) -> None:
    from vqbet_cli.envs.kitchen.env import ORDERS, TASKS

    path = tmp_path / "k.zarr"
    modes = [5, -1, 17]  # the second demo did fewer than four tasks
    with EpisodeStore.create(path, env="kitchen", fps=12.5, obs_keys=["obs"]) as store:
        for e, mode in enumerate(modes):
            obs = np.full((6, 30), e, dtype=np.float32)
            store.append_episode(
                {"obs": obs, "action": np.zeros((6, 9), np.float32)}, {"env_mode": mode}
            )
    goals = draw_goals(path, "kitchen", 3, range(30))
    assert {g.source["episode"] for g in goals} == {0, 2}
    for goal in goals:
        mode = modes[goal.source["episode"]]
        assert goal.command == {"tasks": [TASKS[i] for i in ORDERS[mode]]}
        assert goal.observations.shape == (3, 30)
    with pytest.raises(DataError, match="none of its 1 episodes gives a kitchen goal"):
        draw_goals(path, "kitchen", 3, [0], episodes=[1])


def test_a_sequence_policy_is_commanded_the_drawn_demos_sub_goal_steps_in_order(
    tmp_path: Path,
) -> None:
    from vqbet_cli.envs.kitchen.env import ORDERS, TASKS, task_definitions

    indices, targets, _ = task_definitions()
    order = ["kettle", "microwave", "light switch", "top burner"]
    obs = np.zeros((9, 30), dtype=np.float32)
    for step, task in zip((2, 4, 6, 8), order, strict=True):
        obs[step:, indices[task]] = targets[task]
    path = tmp_path / "k.zarr"
    with EpisodeStore.create(path, env="kitchen", fps=12.5, obs_keys=["obs"]) as store:
        mode = ORDERS.index(tuple(TASKS.index(t) for t in order))
        store.append_episode(
            {"obs": obs, "action": np.zeros((9, 9), np.float32)}, {"env_mode": mode}
        )
    (sequence,) = draw_goals(path, "kitchen", 8, [0], source="sequence")
    assert sequence.command == {"tasks": order}
    np.testing.assert_array_equal(sequence.observations, obs[[2, 2, 4, 4, 6, 6, 8, 8]])
    (final,) = draw_goals(path, "kitchen", 8, [0])
    np.testing.assert_array_equal(final.observations, obs[1:])


def test_a_scene_goal_is_built_from_the_episodes_first_observation() -> None:
    from vqbet_cli.envs.blockpush.goals import GOALS, scene_goal
    from vqbet_cli.evaluate.goals import CommandedGoal

    first = np.arange(16, dtype=np.float32)
    goal = CommandedGoal(seed=0, observations=None, command={"assignment": [0, 1]})
    np.testing.assert_array_equal(
        goal.goal_window(GOALS, first, 2), scene_goal(first, {"assignment": [0, 1]}, 2)
    )
    assert "observations" not in goal.as_json()


def test_the_line_says_whether_goals_are_final_observations_or_built_from_scenes() -> None:
    from vqbet_cli.evaluate.goals import _drawn_from

    assert _drawn_from("pusht", "3 held-out episodes", "p.zarr") == (
        "random: final observations of 3 held-out episodes of p.zarr"
    )
    assert _drawn_from("blockpush", "its episodes", "b.zarr") == (
        "random: commands of its episodes of b.zarr (goals built from each scene)"
    )
