"""BlockPush: push two blocks into two targets in any of 4 orders (IBC's multimodal task).

`env` the simulator, `expert` the scripted oracle, `render` its frames, `metrics` its
metrics and outcome labels, `scene` its plot.
"""

from __future__ import annotations

from typing import Any

from vqbet_cli.envs.blockpush import goals, metrics, scene
from vqbet_cli.envs.spec import EnvSpec, LegendLine, PlotScene


def _env_class() -> type:
    from vqbet_cli.envs.blockpush.env import BlockPushEnv  # pymunk loads here

    return BlockPushEnv


def _make_expert(env: Any, rng: Any, noise: float = 0.0, mistakes: float = 0.0) -> Any:
    from vqbet_cli.envs.blockpush.expert import make_expert

    return make_expert(env, rng, noise, mistakes)


SPEC = EnvSpec(
    name="blockpush",
    env_class=_env_class,
    gym_id="vqbet/BlockPush-v0",
    description=(
        "Push two blocks into two targets, in any of 4 orders (IBC's multimodal BlockPush)"
    ),
    expert=_make_expert,
    metrics=metrics.blockpush_metrics,
    outcome=metrics.blockpush_outcome,
    data_outcome=metrics.blockpush_data_outcome,
    scene=PlotScene(
        scene.draw_blockpush,
        legend=(LegendLine("pusher", 1.2), LegendLine("blocks", 0.8, "--")),
        path_columns=(0, 1, 3, 4, 12, 13),  # both blocks' and the pusher's paths
    ),
    main_metric="p2",
    score="n_placed",
    headline=("p2", "p1", "mode_entropy_bits"),
    memory_mb=0.2,  # benchmarks/performance/env_memory.py: 0.2 MB per instance
    goals=goals.GOALS,
)
