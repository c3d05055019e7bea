"""Kitchen's commanded goals: four tasks in order, scored in the commanded order."""

from __future__ import annotations

import numpy as np
import pytest

from vqbet_cli.envs.kitchen.goals import (
    GOALS,
    commanded_in_order,
    commanded_tasks,
    tasks_reached,
)
from vqbet_cli.envs.kitchen.metrics import kitchen_metrics
from vqbet_cli.evaluate.rollouts import Episode

ORDER = ["kettle", "microwave", "light switch", "top burner"]


def test_tasks_count_while_they_follow_the_commanded_order() -> None:
    commanded = [1, 0, 2, 6]
    assert commanded_in_order(commanded, [1, 0, 2, 6]) == 4
    assert commanded_in_order(commanded, []) == 0
    assert commanded_in_order(commanded, [0, 1, 2, 6]) == 1  # the first two swapped
    assert commanded_in_order(commanded, [1, 3, 0, 5]) == 2  # others in between: no matter
    assert commanded_in_order(commanded, [2, 6, 1]) == 1  # done early counts for nothing


def test_a_demo_with_four_tasks_gives_its_order_and_one_with_fewer_none() -> None:
    from vqbet_cli.envs.kitchen.env import ORDERS, TASKS

    mode = ORDERS.index(tuple(TASKS.index(t) for t in ORDER))
    assert GOALS.command({}, {"env_mode": np.int64(mode)}) == {"tasks": ORDER}
    assert GOALS.command({}, {"env_mode": np.int64(-1)}) is None
    assert GOALS.reset_options({"tasks": ORDER}) == {"tasks": ORDER}
    assert commanded_tasks({"tasks": ORDER}) == [TASKS.index(t) for t in ORDER]


@pytest.mark.parametrize(
    "tasks",
    [ORDER[:3], [*ORDER[:3], "kettle"], [*ORDER[:3], "dishwasher"], "kettle", None],
)
def test_a_command_that_is_not_four_distinct_tasks_is_refused(tasks: object) -> None:
    with pytest.raises(ValueError, match="4 distinct tasks"):
        GOALS.reset_options({"tasks": tasks})


def _episode(**info: object) -> Episode:
    episode = Episode(seed=0)
    episode.record_info(dict(info))
    return episode


def test_metrics_score_commanded_sequences_beside_the_plain_counts() -> None:
    episodes = [
        _episode(tasks_done=4, completed=[1, 0, 2, 6], commanded=[1, 0, 2, 6], commanded_done=4),
        _episode(tasks_done=4, completed=[0, 1, 2, 6], commanded=[1, 0, 2, 6], commanded_done=1),
        _episode(tasks_done=2, completed=[3, 4], commanded=[1, 0, 2, 6], commanded_done=0),
    ]
    m = kitchen_metrics(episodes)
    assert m["tasks_mean"]["mean"] == pytest.approx(10 / 3)
    assert m["goal_tasks_mean"]["mean"] == pytest.approx(5 / 3)
    assert [m[f"goal_p{k}"]["mean"] for k in range(1, 5)] == pytest.approx(
        [2 / 3, 1 / 3, 1 / 3, 1 / 3]
    )
    # Without commands there are no goal metrics.
    assert "goal_tasks_mean" not in kitchen_metrics([_episode(tasks_done=1, completed=[0])])


def test_the_env_scores_the_commanded_sequence_as_the_expert_does_it() -> None:
    pytest.importorskip("gymnasium_robotics")
    from vqbet_cli.envs.kitchen.env import KitchenEnv
    from vqbet_cli.envs.kitchen.expert import KitchenExpert

    env = KitchenEnv()
    # The expert does ORDER; the command swaps its first two tasks.
    commanded = [ORDER[1], ORDER[0], *ORDER[2:]]
    obs, info = env.reset(seed=0, options={"tasks": commanded})
    assert info["commanded_done"] == 0
    expert = KitchenExpert(env, ORDER, np.random.default_rng(0))
    expert.reset(obs)
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert env.completed == ORDER
    assert info["commanded_done"] == 1  # the kettle came before the microwave
    _, info = env.reset(seed=0)
    assert "commanded_done" not in info  # no command, no score


def test_the_steps_where_tasks_are_first_done_are_read_off_the_states() -> None:
    from vqbet_cli.envs.kitchen.env import task_definitions

    indices, goals, _ = task_definitions()
    states = np.zeros((6, 30))
    states[2:, indices["microwave"]] = goals["microwave"]  # done at step 2 and after
    states[4:, indices["kettle"]] = goals["kettle"]
    states[5, indices["kettle"]] = 0.0  # knocked off again: still first done at 4
    assert tasks_reached(states).tolist() == [False, False, True, False, True, False]
    assert GOALS.subgoals is tasks_reached
    with pytest.raises(ValueError, match=r"\(30,\) states"):
        tasks_reached(np.zeros((6, 59)))
