"""Kitchen's commanded goals: a sequence of four tasks, scored in the commanded order.

A goal comes from a demonstration that completed four tasks: its last observations (the
kitchen with those tasks done) for the policy, and its task order (`meta/env_mode`, which
`vqbet data collect` records) for the environment. The kitchen always starts the same, so
a demonstration's final state is a goal any episode can reach. The score is how many of
the commanded tasks were done in the commanded order (`commanded_in_order`).

Its named sub-goals are the seven tasks: `tasks_reached` marks the steps of a demonstration
where a task is first done, read off the 30-number state as the simulator judges it (the
`subgoal` hindsight source trains on them, docs/goals.md)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vqbet_cli.envs.spec import GoalTask, first_steps

MODE_META = "env_mode"


def command(arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, Any] | None:
    """{"tasks": [four task names in order]}: the order a demonstration completed them in
    (None where it completed fewer than four)."""
    from vqbet_cli.envs.kitchen.env import ORDERS, TASKS

    mode = int(meta[MODE_META])
    if not 0 <= mode < len(ORDERS):
        return None
    return {"tasks": [TASKS[i] for i in ORDERS[mode]]}


def commanded_tasks(goal: Mapping[str, Any]) -> list[int]:
    """The commanded tasks as indices into TASKS; a ValueError unless they are four
    distinct task names."""
    from vqbet_cli.envs.kitchen.env import N_TASKS, TASKS

    tasks = goal.get("tasks")
    if (
        not isinstance(tasks, list | tuple)
        or len(tasks) != N_TASKS
        or len(set(tasks)) != N_TASKS
        or not all(task in TASKS for task in tasks)
    ):
        raise ValueError(f"a kitchen goal is {N_TASKS} distinct tasks of {', '.join(TASKS)}")
    return [TASKS.index(task) for task in tasks]


def reset_options(goal: Mapping[str, Any]) -> dict[str, Any]:
    from vqbet_cli.envs.kitchen.env import TASKS

    return {"tasks": [TASKS[i] for i in commanded_tasks(goal)]}


def commanded_in_order(commanded: Sequence[int], completed: Sequence[int]) -> int:
    """How many of the commanded tasks were done in the commanded order: the longest start
    of `commanded` that `completed` contains in that order (other tasks in between count
    neither for nor against)."""
    done = 0
    for task in completed:
        if done < len(commanded) and task == commanded[done]:
            done += 1
    return done


def tasks_reached(obs: Any) -> np.ndarray:
    """A bool per step of an episode's 30-number states (T, 30): true where a task is first
    within the simulator's distance of its goal (a task, once done, stays done)."""
    from vqbet_cli.envs.kitchen.env import STATE_DIM, task_definitions

    states = np.asarray(obs, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != STATE_DIM:
        raise ValueError(
            f"kitchen sub-goals are read off ({STATE_DIM},) states, not {states.shape[1:]}"
        )
    indices, goals, threshold = task_definitions()
    # The state is the full qpos (robot 9, objects 21): the task's indices read it directly.
    done = (
        np.linalg.norm(states[:, index] - goals[task], axis=1) < threshold
        for task, index in indices.items()
    )
    return first_steps(done, len(states))


GOALS = GoalTask(
    keys=(),
    meta_keys=(MODE_META,),
    command=command,
    reset_options=reset_options,
    keys_help="tasks: four distinct task names, in the order to do them",
    main_metric="goal_tasks_mean",
    subgoals=tasks_reached,
)
