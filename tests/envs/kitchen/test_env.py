from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics")

from vqbet_cli.envs.kitchen.env import (  # noqa: E402
    ORDERS,
    STATE_DIM,
    TASKS,
    KitchenEnv,
    check_mujoco,
    mode_name,
    order_mode,
)
from vqbet_cli.envs.kitchen.expert import KitchenExpert, make_expert  # noqa: E402
from vqbet_cli.errors import NotAvailableError  # noqa: E402


def test_the_observation_is_the_datasets_30_number_state() -> None:
    env = KitchenEnv()
    obs, info = env.reset(seed=0)
    assert obs.shape == (STATE_DIM,) and obs.dtype == np.float32
    # Robot joint positions, then object positions (observation noise is about 1e-3).
    np.testing.assert_allclose(obs[:9], env.data.qpos[:9], atol=5e-3)
    np.testing.assert_allclose(obs[9:], env.data.qpos[9:30], atol=5e-3)
    assert info == {
        "completed": [],
        "n_completed": 0,
        "tasks_done": 0,
        "mode": -1,
        "is_success": False,
    }
    obs, reward, terminated, truncated, info = env.step(np.zeros(9, dtype=np.float32))
    assert obs.shape == (30,) and reward == 0.0 and not terminated and not truncated


def test_episodes_are_cut_at_max_steps() -> None:
    env = KitchenEnv(max_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(9))[3] for _ in range(3)]
    assert flags == [False, False, True]


@pytest.mark.parametrize(
    ("version", "works"), [("3.11.0", True), ("3.2.7", True), ("3.12.0", False), ("4.1.0", False)]
)
def test_mujoco_releases_that_break_the_kitchen_are_refused(version: str, works: bool) -> None:
    if works:
        check_mujoco(version)
    else:
        with pytest.raises(NotAvailableError, match="mujoco<3.12"):
            check_mujoco(version)


def test_the_installed_mujoco_loads_the_kitchen() -> None:
    import mujoco

    check_mujoco()  # the installed release is not one of those refused
    env = KitchenEnv()
    try:
        obs, _ = env.reset(seed=0)
        # The Franka Kitchen model itself: the arm's 9 joints and the scene's objects.
        assert isinstance(env.model, mujoco.MjModel)
        assert env.model.nq > 9 and env.model.nbody > 10
        assert obs.shape == (30,) and np.all(np.isfinite(obs))
    finally:
        env.close()


def test_the_first_kitchens_made_are_freed_once_closed() -> None:
    # A fresh interpreter, so that mujoco (and PyOpenGL, which kept the importing stack
    # alive through a stored ImportError) is first imported while the envs are being made.
    import subprocess
    import sys

    code = (
        "import gc, weakref\n"
        "from vqbet_cli.evaluate.envgroup import EnvGroup\n"
        "group = EnvGroup('kitchen', 2)\n"
        "refs = [weakref.ref(env) for env in group._local.envs.values()]\n"
        "group.close()\n"
        "del group\n"
        "gc.collect()\n"
        "print(sum(ref() is not None for ref in refs))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-1] == "0"


def _expert(env: KitchenEnv, tasks: list[str]) -> KitchenExpert:
    # Any task list (also shorter than 4), for the scripts one at a time.
    expert = KitchenExpert.__new__(KitchenExpert)
    expert.env, expert.tasks, expert.noise = env, tasks, 0.0
    expert.rng, expert.clean_action = np.random.default_rng(0), np.zeros(9)
    return expert


@pytest.mark.parametrize("task", TASKS)
def test_each_script_completes_its_task_from_the_default_start(task: str) -> None:
    env = KitchenEnv(n_tasks=1, max_steps=200)
    obs, _ = env.reset(seed=0)
    expert = _expert(env, [task])
    expert.reset(obs)
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert terminated and env.completed == [task]


@pytest.mark.parametrize("seed", [4, 5, 7])
def test_the_microwave_pull_holds_the_handle_under_collection_noise(seed: int) -> None:
    # With noise 0.02 (the Kitchen collection's) and the old 0.04 rad per arc increment,
    # the hand slipped off the handle at a third of the way on these seeds.
    env = KitchenEnv(n_tasks=1, max_steps=200)
    obs, _ = env.reset(seed=seed)
    expert = _expert(env, ["microwave"])
    expert.noise, expert.rng = 0.02, np.random.default_rng(seed)
    expert.reset(obs)
    for _ in range(200):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        if terminated or truncated:
            break
    assert terminated and env.completed == ["microwave"]


def test_the_expert_does_four_tasks_in_its_order_and_the_env_reports_it() -> None:
    env = KitchenEnv()
    obs, _ = env.reset(seed=3)
    expert = make_expert(env, np.random.default_rng(3))
    expert.reset(obs)
    actions = []
    while True:
        actions.append(expert.act(obs))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated:
            break
    assert info["is_success"] and env.completed == expert.tasks
    assert info["mode"] == expert.mode == order_mode(expert.tasks)
    assert mode_name(info["mode"]) == " > ".join(expert.tasks)
    # Smooth commands, not chatter: the arm joints' actions change little from step to step
    # (in this episode 0.25 per joint per step with the old gain of 3, 0.08 now).
    change = np.abs(np.diff(np.array(actions)[:, :7], axis=0)).mean()
    assert change < 0.12


def test_orders_and_modes() -> None:
    assert len(ORDERS) == 7 * 6 * 5 * 4
    assert order_mode(["kettle", "microwave"]) == -1
    first = order_mode(list(TASKS[:4]))
    assert ORDERS[first] == (0, 1, 2, 3)


def test_noise_perturbs_actions_reproducibly() -> None:
    env = KitchenEnv()
    obs, _ = env.reset(seed=1)
    a = make_expert(env, np.random.default_rng(1), noise=0.1)
    a.reset(obs)
    first = a.act(obs)
    assert not np.allclose(first, a.clean_action)
    env.reset(seed=1)
    b = make_expert(env, np.random.default_rng(1), noise=0.1)
    b.reset(obs)
    np.testing.assert_array_equal(first, b.act(obs))


@pytest.mark.slow
def test_rgb_array_rendering() -> None:
    env = KitchenEnv(render_mode="rgb_array", render_size=64)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0


def test_the_expert_takes_over_after_another_did_a_task_and_wandered_off() -> None:
    env = KitchenEnv()
    obs, info = env.reset(seed=5)
    first = KitchenExpert(
        env, ["slide cabinet", "kettle", "microwave", "light switch"], np.random.default_rng(0)
    )
    plan = ["top burner", "slide cabinet", "bottom burner", "hinge cabinet"]
    second = KitchenExpert(env, plan, np.random.default_rng(1))
    first.reset(obs)
    second.reset(obs)  # at the episode's start, as a collection does: it learns the home pose
    while info.get("n_completed", 0) == 0:
        obs, _, _, _, info = env.step(first.act(obs))
    for _ in range(10):  # then drift somewhere the expert never goes
        obs, _, _, _, info = env.step(np.full(9, 0.1, np.float32))
    second.take_over(obs, info)
    # The done task stays first; the rest of the plan follows, without the done one.
    assert second.tasks == ["slide cabinet", "top burner", "bottom burner", "hinge cabinet"]
    assert second.mode == order_mode(second.tasks)
    while True:
        obs, _, terminated, truncated, info = env.step(second.act(obs))
        if terminated or truncated:
            break
    assert info["is_success"] and env.completed == second.tasks
    assert info["mode"] == second.mode
