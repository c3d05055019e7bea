"""Driving: an intersection of highway-env's with typed token observations and six-waypoint
plans as actions (after VQ-BeT's nuScenes task on GPT-Driver's tokens).

`tokens` the observation layout, `env` the scene and the plan tracker, `expert` the route
and IDM planner, `metrics` closed-loop metrics and labels, `plans` the open-loop scores
(L2 and collisions at 1, 2 and 3 s). highway-env is an optional extra: `pip install
"vqbet-cli[driving]"`.
"""

from __future__ import annotations

from typing import Any

from vqbet_cli.envs.driving import metrics
from vqbet_cli.envs.spec import EnvSpec
from vqbet_cli.errors import NotAvailableError

MISSING = (
    "the driving environment needs highway-env: pip install 'vqbet-cli[driving]' "
    "(or pip install highway-env)"
)


def _env_class() -> type:
    try:
        import highway_env  # noqa: F401
    except ImportError as exc:
        raise NotAvailableError(MISSING) from exc
    from vqbet_cli.envs.driving.env import DrivingEnv

    return DrivingEnv


def _make_expert(env: Any, rng: Any, noise: float = 0.0) -> Any:
    from vqbet_cli.envs.driving.expert import make_expert

    return make_expert(env, rng, noise)


SPEC = EnvSpec(
    name="driving",
    env_class=_env_class,
    gym_id="vqbet/Driving-v0",
    description="a car crosses an intersection of highway-env's: turn left, go straight or"
    " turn right, among traffic",
    expert=_make_expert,
    metrics=metrics.driving_metrics,
    outcome=metrics.driving_outcome,
    data_outcome=metrics.driving_data_outcome,
    main_metric="success_rate",
    score="is_success",
    headline=("success_rate", "crash_rate", "exit_entropy_bits"),
    memory_mb=0.1,  # benchmarks/performance/env_memory.py: 0.1 MB per instance
)
