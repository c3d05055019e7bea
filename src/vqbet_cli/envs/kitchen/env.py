"""Franka Kitchen: gymnasium-robotics' FrankaKitchen-v1 with the original datasets' interface.

Observation: the 30-number state of the relay-kitchen and D4RL datasets, robot joint
positions (9) then object positions (21), i.e. gymnasium-robotics' 59-number observation
at [0:9] + [18:39]. Action: 9 joint velocities in [-1, 1] (7 arm joints, 2 fingers), as the
original; the control step is 0.08 s (12.5 Hz).

All seven tasks can be completed in any order (microwave, kettle, light switch, slide
cabinet, hinge cabinet, bottom burner, top burner; each done once its joints are within 0.3
of their goal). `info["completed"]` lists the completed tasks (indices into TASKS) in the
order they were done, and `info["mode"]` numbers the order of the first four (ORDERS).
An episode succeeds, and ends, once `n_tasks` (4, as in the datasets) are done, or is cut at
`max_steps`: 500 by default, because the scripted expert takes 250-495 steps for four tasks;
the original benchmark's 280 (for its human demonstrations) is BENCHMARK_MAX_STEPS.

MuJoCo: gymnasium-robotics compares joint types with `==` against mujoco's enum, which
stops matching from mujoco 3.12, and the kitchen model then fails to load. The project pins
mujoco < 3.12 (the newest release that works, 3.11, passes every kitchen test);
`check_mujoco` turns a newer one into a clear error instead of an assertion deep inside.
"""

from __future__ import annotations

import itertools
import sys
from typing import Any

import gymnasium as gym
import numpy as np

from vqbet_cli.envs.options import headless_mujoco
from vqbet_cli.errors import NotAvailableError

TASKS = (
    "microwave",
    "kettle",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
    "bottom burner",
    "top burner",
)
N_TASKS = 4
# The scripted expert needs 250-495 steps for 4 tasks (it returns to its home posture
# between tasks, which the original human demonstrations did not); 280 is the original
# benchmark's limit, for data recorded by people (KitchenEnv(max_steps=280)).
MAX_STEPS = 500
BENCHMARK_MAX_STEPS = 280
CONTROL_DT = 0.08
STATE_DIM = 30
# The 30-number state inside gymnasium-robotics' 59-number observation.
STATE_INDEX = np.r_[0:9, 18:39]
FIRST_BAD_MUJOCO = (3, 12)
headless_mujoco()  # before anything imports mujoco
# Every order of 4 distinct tasks, indexed: a completed episode's mode.
ORDERS: tuple[tuple[int, ...], ...] = tuple(itertools.permutations(range(len(TASKS)), N_TASKS))
_ORDER_INDEX = {order: i for i, order in enumerate(ORDERS)}


def check_mujoco(version: str | None = None) -> None:
    """Refuse a MuJoCo release whose kitchen model gymnasium-robotics cannot load."""
    if version is None:
        try:
            import mujoco
        except ImportError:
            raise NotAvailableError(
                "the kitchen environment needs mujoco and gymnasium-robotics: "
                "pip install 'mujoco<3.12' gymnasium-robotics"
            ) from None
        release_import_frames()
        version = mujoco.__version__
    parts = tuple(int(p) for p in version.split(".")[:2] if p.isdigit())
    if parts >= FIRST_BAD_MUJOCO:
        raise NotAvailableError(
            f"mujoco {version} breaks gymnasium-robotics' Franka Kitchen (its joint-type "
            "comparison fails from 3.12 on): pip install 'mujoco<3.12'"
        )


def release_import_frames() -> None:
    """Let go of the call stack that first imported mujoco.

    PyOpenGL 4 (imported by mujoco) keeps the ImportError of its optional accelerator in
    `OpenGL._dispatch._IMPORT_ERROR`. Its traceback holds the frames of that import and,
    through them, every caller's: the first KitchenEnv and the evaluation batch it belonged
    to stayed alive to the end of the process (docs/memory.md)."""
    dispatch = sys.modules.get("OpenGL._dispatch")
    error = getattr(dispatch, "_IMPORT_ERROR", None)
    if isinstance(error, BaseException):
        error.__traceback__ = None


def _kitchen_module() -> Any:
    """gymnasium-robotics' kitchen module. Its package prints a notice about its Adroit
    environments to stderr on import, which has nothing to do with the kitchen: kept quiet."""
    import contextlib
    import io

    with contextlib.redirect_stderr(io.StringIO()):
        from gymnasium_robotics.envs.franka_kitchen import kitchen_env
    release_import_frames()
    return kitchen_env


def task_definitions() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], float]:
    """Each task's qpos indices and goal, and the distance that counts as done, as
    gymnasium-robotics defines them."""
    module = _kitchen_module()
    return module.OBS_ELEMENT_INDICES, module.OBS_ELEMENT_GOALS, float(module.BONUS_THRESH)


def order_mode(completed: list[str]) -> int:
    """The index in ORDERS of the first 4 completed tasks, or -1 when fewer were done."""
    if len(completed) < N_TASKS:
        return -1
    return _ORDER_INDEX[tuple(TASKS.index(t) for t in completed[:N_TASKS])]


def mode_name(mode: int) -> str:
    return " > ".join(TASKS[i] for i in ORDERS[mode])


class KitchenEnv(gym.Env):
    """FrankaKitchen-v1 with the 30-number state, ordered completions and a step limit."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1 / CONTROL_DT}

    def __init__(
        self,
        render_mode: str | None = None,
        render_size: int = 128,
        max_steps: int = MAX_STEPS,
        n_tasks: int = N_TASKS,
    ) -> None:
        check_mujoco()
        Inner = _kitchen_module().KitchenEnv

        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render mode {render_mode!r}")
        self.render_mode = render_mode
        self.max_steps = max_steps
        self.n_tasks = n_tasks
        self._inner = Inner(
            tasks_to_complete=list(TASKS),
            terminate_on_tasks_completed=False,
            render_mode=render_mode,
            width=render_size,
            height=render_size,
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (9,), np.float32)
        self._steps = 0
        self._fast_render = False
        self._commanded: list[int] | None = None  # a commanded task sequence (goals.py)

    # The simulation, for scripted experts and tests (privileged state).
    @property
    def model(self) -> Any:
        return self._inner.robot_env.model

    @property
    def data(self) -> Any:
        return self._inner.robot_env.data

    @property
    def completed(self) -> list[str]:
        return list(self._inner.episode_task_completions)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        from vqbet_cli.envs.kitchen.goals import commanded_tasks

        self._commanded = commanded_tasks(options) if options and "tasks" in options else None
        obs, _ = self._inner.reset(seed=seed)
        self._steps = 0
        return self._state(obs), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        before = len(self._inner.episode_task_completions)
        obs, _, _, _, _ = self._inner.step(np.asarray(action, dtype=np.float64))
        self._steps += 1
        info = self._info()
        reward = float(info["n_completed"] - before)
        terminated = info["n_completed"] >= self.n_tasks
        truncated = not terminated and self._steps >= self.max_steps
        return self._state(obs), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        frame = self._inner.render()
        if not self._fast_render:
            self._disable_expensive_effects()
            frame = self._inner.render()
        return np.asarray(frame)

    def close(self) -> None:
        self._inner.close()

    def _disable_expensive_effects(self) -> None:
        # Shadows and reflections cost most of a frame on a software renderer.
        import mujoco

        viewer = self._inner.robot_env.mujoco_renderer._get_viewer(self.render_mode)
        viewer.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        viewer.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._fast_render = True

    def _state(self, obs: dict[str, Any]) -> np.ndarray:
        return np.asarray(obs["observation"], dtype=np.float32)[STATE_INDEX]

    def _info(self) -> dict[str, Any]:
        done = self.completed
        info = {
            "completed": [TASKS.index(t) for t in done],
            "n_completed": len(done),
            "tasks_done": min(len(done), self.n_tasks),
            "mode": order_mode(done),
            "is_success": len(done) >= self.n_tasks,
        }
        if self._commanded is not None:
            from vqbet_cli.envs.kitchen.goals import commanded_in_order

            info["commanded"] = list(self._commanded)
            info["commanded_done"] = commanded_in_order(self._commanded, info["completed"])
        return info
