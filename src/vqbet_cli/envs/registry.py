"""Environments by name. Entries are cheap to list; an environment's module loads on `make`."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vqbet_cli.errors import UnknownNameError


@dataclass(frozen=True)
class EnvSpec:
    name: str
    entry_point: str  # "module:Class"
    gym_id: str
    description: str
    # "module:function" replaying a recorded store in this env, or None.
    replay: str | None = None
    # "module:function" making the scripted expert, `make_expert(env, rng, noise)`, or None.
    expert: str | None = None
    # "module:function" turning finished evaluation episodes into the env's own metrics.
    metrics: str | None = None
    # "module:function" labelling a finished rollout from its last info (see evaluate/outcomes).
    outcome: str | None = None
    # "module:function" labelling a stored episode `(arrays, meta)` the same way.
    data_outcome: str | None = None
    # The key of `vqbet eval`'s metrics that ranks checkpoints (higher is better).
    main_metric: str = "success_rate"
    # The last info's key that scores one episode, for the score histogram of `vqbet eval`.
    score: str = "is_success"
    # The metrics a comparison of policies shows (`vqbet ablate`), the main one first.
    headline: tuple[str, ...] = ("success_rate",)
    # Resident memory of one more instance, in MB (benchmarks/performance/env_memory.py):
    # sizes `vqbet eval`'s default batch (evaluate/budget.py). None: not measured, not capped.
    memory_mb: float | None = None

    def load(self) -> Callable[..., Any]:
        return resolve_target(self.entry_point)

    @property
    def fps(self) -> float | None:
        """The environment's control rate (its Gymnasium `render_fps`), for stored episodes."""
        return getattr(self.load(), "metadata", {}).get("render_fps")


ENVS: dict[str, EnvSpec] = {
    spec.name: spec
    for spec in (
        EnvSpec(
            name="pusht",
            entry_point="vqbet_cli.envs.pusht:PushTEnv",
            gym_id="vqbet/PushT-v0",
            description=(
                "Push a T block onto a goal pose (Diffusion Policy's PushT; 20-d keypoints)"
            ),
            replay="vqbet_cli.envs.replay:replay_pusht",
            metrics="vqbet_cli.evaluate.metrics:pusht_metrics",
            outcome="vqbet_cli.evaluate.outcomes:pusht_outcome",
            data_outcome="vqbet_cli.evaluate.outcomes:pusht_data_outcome",
            main_metric="final_coverage",
            score="coverage",
            headline=("final_coverage", "max_coverage", "success_rate", "entropy_bits"),
            memory_mb=0.5,  # benchmarks/performance/env_memory.py: 0.5 MB per instance
        ),
        EnvSpec(
            name="blockpush",
            entry_point="vqbet_cli.envs.blockpush:BlockPushEnv",
            gym_id="vqbet/BlockPush-v0",
            description=(
                "Push two blocks into two targets, in any of 4 orders (IBC's multimodal BlockPush)"
            ),
            expert="vqbet_cli.envs.blockpush_oracle:make_expert",
            metrics="vqbet_cli.evaluate.metrics:blockpush_metrics",
            outcome="vqbet_cli.evaluate.outcomes:blockpush_outcome",
            data_outcome="vqbet_cli.evaluate.outcomes:blockpush_data_outcome",
            main_metric="p2",
            score="n_placed",
            headline=("p2", "p1", "mode_entropy_bits"),
            memory_mb=0.2,  # benchmarks/performance/env_memory.py: 0.2 MB per instance
        ),
        EnvSpec(
            name="kitchen",
            entry_point="vqbet_cli.envs.kitchen:KitchenEnv",
            gym_id="vqbet/Kitchen-v0",
            description=(
                "Franka Kitchen (gymnasium-robotics): 4 of 7 tasks in any order, 30-d state"
            ),
            expert="vqbet_cli.envs.kitchen_expert:make_expert",
            metrics="vqbet_cli.evaluate.metrics:kitchen_metrics",
            outcome="vqbet_cli.evaluate.outcomes:kitchen_outcome",
            data_outcome="vqbet_cli.evaluate.outcomes:kitchen_data_outcome",
            main_metric="tasks_mean",
            score="tasks_done",
            headline=("tasks_mean", "p4", "entropy_bits"),
            # benchmarks/performance/env_memory.py: 58.7 to 64.6 MB per instance (--count 30, 20,
            # 10); the highest, rounded up. Mostly each instance's own MuJoCo model
            # (54 MB, 30 of them textures, loaded even when nothing is rendered).
            memory_mb=65.0,
        ),
    )
}


def resolve_target(target: str) -> Any:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def get_spec(name: str) -> EnvSpec:
    if name not in ENVS:
        raise UnknownNameError("environment", name, list(ENVS))
    return ENVS[name]


def make_env(name: str, **kwargs: Any) -> Any:
    """Construct a registered environment by its registry name."""
    return get_spec(name).load()(**kwargs)


def env_names() -> list[str]:
    return sorted(ENVS)
