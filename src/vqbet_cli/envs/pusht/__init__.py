"""PushT: push a T block onto a goal pose (Diffusion Policy's task, 20-d keypoint state).

`env` the simulator, `geometry` the shapes, `render` its frames, `metrics` its metrics and
outcome labels, `scene` its plot, `replay` the check against the human demos, `source`
where those demos are published, `importing` how their buffers become episode stores.
"""

from __future__ import annotations

from vqbet_cli.envs.pusht import importing, metrics, replay, scene, source
from vqbet_cli.envs.spec import EnvSpec, PlotScene


def _env_class() -> type:
    from vqbet_cli.envs.pusht.env import PushTEnv  # pymunk and shapely load here

    return PushTEnv


SPEC = EnvSpec(
    name="pusht",
    env_class=_env_class,
    gym_id="vqbet/PushT-v0",
    description="Push a T block onto a goal pose (Diffusion Policy's PushT; 20-d keypoints)",
    replay=replay.replay_pusht,
    metrics=metrics.pusht_metrics,
    outcome=metrics.pusht_outcome,
    data_outcome=metrics.pusht_data_outcome,
    scene=PlotScene(scene.draw_pusht),
    source=source.SOURCE,
    import_adapter=importing.ADAPTER,
    main_metric="final_coverage",
    score="coverage",
    headline=("final_coverage", "max_coverage", "success_rate", "entropy_bits"),
    memory_mb=0.5,  # benchmarks/performance/env_memory.py: 0.5 MB per instance
)
