"""Franka Kitchen (gymnasium-robotics): 4 of 7 tasks in any order, 30-d state.

`env` the simulator, `expert` the scripted expert, `metrics` its metrics and outcome
labels, `importers` the published Kitchen data formats (BeT's arrays, D4RL and Minari),
`goals` the task sequences a goal-conditioned policy is commanded.
"""

from __future__ import annotations

from typing import Any

from vqbet_cli.envs.kitchen import goals, metrics
from vqbet_cli.envs.kitchen.importers import KITCHEN_IMPORTERS
from vqbet_cli.envs.spec import EnvSpec


def _env_class() -> type:
    from vqbet_cli.envs.kitchen.env import KitchenEnv  # MuJoCo loads on the first instance

    return KitchenEnv


def _make_expert(env: Any, rng: Any, noise: float = 0.0) -> Any:
    from vqbet_cli.envs.kitchen.expert import make_expert

    return make_expert(env, rng, noise)


SPEC = EnvSpec(
    name="kitchen",
    env_class=_env_class,
    gym_id="vqbet/Kitchen-v0",
    description="Franka Kitchen (gymnasium-robotics): 4 of 7 tasks in any order, 30-d state",
    expert=_make_expert,
    metrics=metrics.kitchen_metrics,
    outcome=metrics.kitchen_outcome,
    data_outcome=metrics.kitchen_data_outcome,
    importers=KITCHEN_IMPORTERS,
    main_metric="tasks_mean",
    score="tasks_done",
    headline=("tasks_mean", "p4", "entropy_bits"),
    # benchmarks/performance/env_memory.py: 58.7 to 64.6 MB per instance (--count 30, 20,
    # 10); the highest, rounded up. Mostly each instance's own MuJoCo model (54 MB, 30 of
    # them textures, loaded even when nothing is rendered).
    memory_mb=65.0,
    goals=goals.GOALS,
)
