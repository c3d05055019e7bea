"""UR3 BlockPush: a UR3 arm pushes two blocks into their goal circles, either block first.

`scene` the MuJoCo model, `env` the simulator, `expert` the scripted oracle, `metrics` its
metrics and outcome labels, `plot` its plot scene, `goals` its commanded orders.
"""

from __future__ import annotations

from typing import Any

from vqbet_cli.envs.spec import EnvSpec, LegendLine, PlotScene
from vqbet_cli.envs.ur3blockpush import goals, metrics, plot


def _env_class() -> type:
    from vqbet_cli.envs.ur3blockpush.env import UR3BlockPushEnv  # mujoco loads here

    return UR3BlockPushEnv


def _make_expert(env: Any, rng: Any, noise: float = 0.0) -> Any:
    from vqbet_cli.envs.ur3blockpush.expert import make_expert

    return make_expert(env, rng, noise)


SPEC = EnvSpec(
    name="ur3blockpush",
    env_class=_env_class,
    gym_id="vqbet/UR3BlockPush-v0",
    description="A UR3 arm pushes two blocks into their goal circles, either block first",
    expert=_make_expert,
    metrics=metrics.ur3_metrics,
    outcome=metrics.ur3_outcome,
    data_outcome=metrics.ur3_data_outcome,
    scene=PlotScene(
        plot.draw_ur3,
        legend=(LegendLine("effector", 1.1), LegendLine("blocks", 0.7, "--")),
        path_columns=(0, 1, 2, 3, 4, 5),  # the effector's and both blocks' paths
    ),
    main_metric="blocks_mean",
    score="n_placed",
    headline=("blocks_mean", "p2", "mode_entropy_bits"),
    memory_mb=1.1,  # benchmarks/performance/env_memory.py: 1.1 MB per instance
    goals=goals.GOALS,
)
