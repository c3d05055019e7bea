"""Multimodal Ant: Gymnasium's Ant walks to the four corners of a square, in any order.

`env` the simulator, `expert` the scripted gait and its steering, `metrics` its metrics and
outcome labels, `plot` its plot scene, `goals` its commanded corners.
"""

from __future__ import annotations

from typing import Any

from vqbet_cli.envs.ant import goals, metrics, plot
from vqbet_cli.envs.spec import EnvSpec, LegendLine, PlotScene


def _env_class() -> type:
    from vqbet_cli.envs.ant.env import AntArenaEnv  # mujoco loads here

    return AntArenaEnv


def _make_expert(env: Any, rng: Any, noise: float = 0.0) -> Any:
    from vqbet_cli.envs.ant.expert import make_expert

    return make_expert(env, rng, noise)


SPEC = EnvSpec(
    name="ant",
    env_class=_env_class,
    gym_id="vqbet/MultimodalAnt-v0",
    description="Gymnasium's Ant walks to the four corners of a square, in any order",
    expert=_make_expert,
    metrics=metrics.ant_metrics,
    outcome=metrics.ant_outcome,
    data_outcome=metrics.ant_data_outcome,
    scene=PlotScene(
        plot.draw_ant,
        legend=(LegendLine("torso", 0.9),),
        path_columns=(0, 1),  # torso x, y
    ),
    main_metric="goals_mean",
    score="n_reached",
    headline=("goals_mean", "p4", "order_entropy_bits"),
    memory_mb=1.1,  # benchmarks/performance/env_memory.py: 1.1 MB per instance
    goals=goals.GOALS,
)
