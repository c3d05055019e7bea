"""Reach: move a point to either of two goals (the worked example of a new environment)."""

from __future__ import annotations

from vqbet_cli.envs.spec import EnvSpec, PlotScene

from . import expert, metrics, scene


def _env_class() -> type:
    from .env import ReachEnv

    return ReachEnv


SPEC = EnvSpec(
    name="reach",
    env_class=_env_class,
    gym_id="vqbet/Reach-v0",
    description="Move a point to either of two goals (the worked example)",
    expert=expert.make_expert,
    metrics=metrics.reach_metrics,
    outcome=metrics.reach_outcome,
    data_outcome=metrics.reach_data_outcome,
    scene=PlotScene(scene.draw_reach),
    score="closeness",
    headline=("success_rate", "goal_entropy_bits"),
)
