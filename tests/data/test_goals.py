"""Goals by hindsight: the steps a training window is conditioned on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vqbet_cli.config import GoalConfig
from vqbet_cli.data.demonstrations import step_windows
from vqbet_cli.data.goals import (
    GoalSampler,
    check_goal_source,
    commanded_observations,
    episode_sequence_indices,
    final_goal_indices,
    future_goal_indices,
    scene_goal_observations,
    sequence_goal_indices,
    subgoal_goal_indices,
    subgoals_reached,
)
from vqbet_cli.errors import UsageError

# Episodes of 5, 2 and 7 steps: global steps 0-4, 5-6, 7-13.
ENDS = np.array([5, 7, 14])
EPISODE_OF = np.repeat(np.arange(3), np.diff(np.concatenate([[0], ENDS])))


def test_final_goals_are_the_episodes_last_steps_padded_at_its_start() -> None:
    windows = step_windows(ENDS, np.arange(3))
    goals = final_goal_indices(ENDS, windows, 3)
    assert goals.shape == (14, 3)
    np.testing.assert_array_equal(goals[0], [2, 3, 4])  # every step of episode 0 alike
    np.testing.assert_array_equal(goals[4], [2, 3, 4])
    # An episode shorter than the goal window repeats its first step.
    np.testing.assert_array_equal(goals[5], [5, 5, 6])
    np.testing.assert_array_equal(goals[13], [11, 12, 13])


def test_future_goals_lie_after_the_window_in_its_own_episode() -> None:
    windows = step_windows(ENDS, np.arange(3))
    rng = np.random.default_rng(0)
    starts = np.concatenate([[0], ENDS[:-1]])
    for _ in range(50):
        goals = future_goal_indices(ENDS, windows, 3, rng.random(len(windows)))
        now = starts[windows[:, 0]] + windows[:, 1]
        last = ENDS[windows[:, 0]] - 1
        # Same episode only, and strictly after the window's step unless it is the last.
        assert (EPISODE_OF[goals] == windows[:, :1]).all()
        after = now < last
        assert (goals[after] > now[after, None]).all()
        assert (goals[~after] == now[~after, None]).all()
        # A segment of consecutive steps, the first one repeated where it was clipped.
        assert (np.diff(goals, axis=1) >= 0).all() and (np.diff(goals, axis=1) <= 1).all()


def test_future_goal_ends_cover_every_later_step() -> None:
    windows = np.array([[2, 1]])  # episode 2, step 1 (global 8): futures end at 9 .. 13
    ends = {
        int(future_goal_indices(ENDS, windows, 1, np.array([u]))[0, 0])
        for u in np.linspace(0, 0.999, 200)
    }
    assert ends == {9, 10, 11, 12, 13}
    # u just below 1 never passes the episode's end.
    assert future_goal_indices(ENDS, windows, 2, np.array([1 - 1e-12]))[0].tolist() == [12, 13]


# Sub-goals reached at global steps 2 (episode 0), 9 and 12 (episode 2); none in episode 1.
REACHED = np.isin(np.arange(14), [2, 9, 12])


def test_subgoal_goals_end_where_the_next_sub_goal_of_the_same_episode_is_reached() -> None:
    windows = step_windows(ENDS, np.arange(3))
    goals = subgoal_goal_indices(ENDS, windows, 2, REACHED)
    # Episode 0: before step 2 the goal ends there; after it none is left: its last steps.
    np.testing.assert_array_equal(goals[0], [1, 2])
    np.testing.assert_array_equal(goals[1], [2, 2])  # clipped to stay after the step
    np.testing.assert_array_equal(goals[2], [3, 4])  # a sub-goal at the step itself is past
    np.testing.assert_array_equal(goals[4], [4, 4])  # the last step: its own
    # Episode 1 reaches none: its last steps, never episode 2's sub-goal at 9.
    np.testing.assert_array_equal(goals[5], [6, 6])
    # Episode 2: 9 until it is passed, then 12, then the episode's end.
    np.testing.assert_array_equal(goals[7], [8, 9])
    np.testing.assert_array_equal(goals[9], [11, 12])
    np.testing.assert_array_equal(goals[12], [13, 13])
    assert (EPISODE_OF[goals] == windows[:, :1]).all()


def test_sub_goals_are_marked_episode_by_episode_by_the_environment() -> None:
    obs = np.zeros((14, 30), dtype=np.float32)
    with pytest.raises(UsageError, match="named sub-goals.*this data's environment is pusht"):
        subgoals_reached("pusht", obs, ENDS)
    with pytest.raises(UsageError, match="not recorded"):
        subgoals_reached(None, obs, ENDS)


def test_sequence_goals_hold_the_episodes_sub_goal_steps_in_order_spread_over_the_slots() -> None:
    per_episode = episode_sequence_indices(ENDS, 5, REACHED)
    np.testing.assert_array_equal(per_episode[0], [2, 2, 2, 2, 2])  # one sub-goal: all slots
    np.testing.assert_array_equal(per_episode[1], [5, 5, 5, 5, 6])  # none: its last steps
    np.testing.assert_array_equal(per_episode[2], [9, 9, 9, 12, 12])  # two, in order
    # Four sub-goals over ten slots: each appears, the earlier ones first.
    four = np.isin(np.arange(14), [7, 8, 10, 13])
    assert episode_sequence_indices(ENDS, 10, four)[2].tolist() == [
        7,
        7,
        7,
        8,
        8,
        10,
        10,
        10,
        13,
        13,
    ]
    # Every window of an episode gets that episode's sequence, whatever its step.
    windows = step_windows(ENDS, np.arange(3))
    goals = sequence_goal_indices(ENDS, windows, 5, REACHED)
    np.testing.assert_array_equal(goals, per_episode[windows[:, 0]])


def test_a_commanded_sequence_goal_is_built_from_a_kitchen_demo_as_training_built_it() -> None:
    from vqbet_cli.envs.kitchen.env import task_definitions

    indices, targets, _ = task_definitions()
    states = np.random.default_rng(1).normal(0, 0.01, (8, 30)).astype(np.float32)
    states[3:, indices["kettle"]] = targets["kettle"]  # first done at step 3
    states[6:, indices["microwave"]] = targets["microwave"]  # then at step 6
    sequence = commanded_observations(states, 4, "sequence", "kitchen")
    np.testing.assert_array_equal(sequence, states[[3, 3, 6, 6]])
    reached = subgoals_reached("kitchen", states, np.array([8]))
    np.testing.assert_array_equal(states[episode_sequence_indices([8], 4, reached)[0]], sequence)
    np.testing.assert_array_equal(commanded_observations(states, 2), states[6:])  # final
    with pytest.raises(UsageError, match="goal source 'sequence' needs data of an environment"):
        check_goal_source("sequence", "pusht")


@pytest.mark.parametrize("source", ["final", "future", "subgoal", "sequence"])
def test_the_sampler_is_seeded_and_its_generator_restores(source: str) -> None:
    windows = step_windows(ENDS, np.arange(3))
    rows = torch.arange(14)
    goal = GoalConfig(window=2, source=source)
    first = GoalSampler(ENDS, windows, goal, seed=3, reached=REACHED)
    again = GoalSampler(ENDS, windows, goal, seed=3, reached=REACHED)
    a = first(rows)
    assert a.shape == (14, 2)
    torch.testing.assert_close(a, again(rows))
    state = first.generator.get_state()
    later = first(rows)
    first.generator.set_state(state)
    torch.testing.assert_close(first(rows), later)
    if source == "future":  # drawn anew per batch: some row's goal changes
        assert any(not torch.equal(first(rows), later) for _ in range(5))


def _blockpush_store(path: Path, metas: list[dict]) -> np.ndarray:
    """A BlockPush store of episodes of 5, 2 and 7 steps (ENDS) with `metas`; its obs."""
    from vqbet_cli.data.store import EpisodeStore

    obs = np.random.default_rng(0).normal(size=(int(ENDS[-1]), 16)).astype(np.float32)
    with EpisodeStore.create(path, env="blockpush", fps=10, obs_keys=["obs"]) as store:
        for episode, meta in enumerate(metas):
            steps = np.equal(EPISODE_OF, episode)
            actions = np.zeros((int(steps.sum()), 2), np.float32)
            store.append_episode({"obs": obs[steps], "action": actions}, meta)
    return obs


def test_scene_goals_are_built_as_evaluation_builds_them_and_failed_demos_keep_their_end(
    tmp_path: Path,
) -> None:
    from vqbet_cli.envs.blockpush.goals import GOALS, scene_goal

    metas = [
        {"env_mode": 2, "success": True},
        {"env_mode": 0, "success": False},  # placed no block into its target: no command
        {"env_mode": 1, "success": True},
    ]
    obs = _blockpush_store(tmp_path / "b.zarr", metas)
    goals = scene_goal_observations(tmp_path / "b.zarr", "blockpush", obs, ENDS, 2)
    assert goals.shape == (3, 2, 16) and goals.dtype == np.float32
    for episode, start in ((0, 0), (2, 7)):
        command = GOALS.command({}, metas[episode])
        np.testing.assert_array_equal(goals[episode], scene_goal(obs[start], command, 2))
    np.testing.assert_array_equal(goals[1], obs[5:7])  # the failed demo's last steps
    # The sampler indexes them after the data's steps, one goal per episode.
    windows = step_windows(ENDS, np.arange(3))
    sampler = GoalSampler(ENDS, windows, GoalConfig(2, "scene"), seed=0, scene=goals)
    table = np.concatenate([obs, sampler.extra_obs])
    rows = torch.arange(len(windows))
    np.testing.assert_array_equal(table[sampler(rows).numpy()], goals[windows[:, 0]])


def test_scene_goals_need_an_environment_that_builds_goals_from_its_scene() -> None:
    check_goal_source("scene", "blockpush")
    check_goal_source("final", "pusht")
    for env in ("pusht", "kitchen", None):
        with pytest.raises(UsageError, match="goal source 'scene' needs data of an environment"):
            check_goal_source("scene", env)
    with pytest.raises(ValueError, match="scene goals need"):
        GoalSampler(ENDS, step_windows(ENDS, np.arange(3)), GoalConfig(2, "scene"), seed=0)
