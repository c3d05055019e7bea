"""PushT: push a T block onto a goal pose (Diffusion Policy's task, 20-d keypoint state).

`env` the simulator, `geometry` the shapes, `render` its frames, `metrics` its metrics and
outcome labels, `scene` its plot, `replay` the check against the human demos, `source`
where those demos are published, `importing` how their buffers become episode stores,
`goals` the goal poses a goal-conditioned policy is commanded.
"""

from __future__ import annotations

import dataclasses

from vqbet_cli.envs.pusht import goals, importing, metrics, replay, scene, source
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
    scene=PlotScene(scene.draw_pusht, path_columns=(18, 19)),  # the agent (block: first row)
    source=source.SOURCE,
    import_adapter=importing.ADAPTER,
    main_metric="final_coverage",
    score="coverage",
    headline=("final_coverage", "max_coverage", "success_rate", "entropy_bits"),
    memory_mb=0.5,  # benchmarks/performance/env_memory.py: 0.5 MB per instance
    camera_env="pusht-image",
    goals=goals.GOALS,
)

# Diffusion Policy's image task: the same simulator observed as the rendered 96x96 frame
# (`img`) and the agent position (`agent_pos`), the keys of the recorded demos' store.
IMAGE_SPEC = dataclasses.replace(
    SPEC,
    name="pusht-image",
    gym_id="vqbet/PushTImage-v0",
    description="PushT seen by a camera: the 96x96 frame plus the agent position",
    replay=None,
    source=None,
    import_adapter=None,
    memory_mb=0.6,  # benchmarks/performance/env_memory.py: 0.6 MB per instance
    options={"obs_mode": "image"},
    camera_env=None,
    goals=None,  # goals over camera observations are not available yet
    plot_states=scene.keypoint_vectors,
)

# Two cameras: the same frame and a second view riding on the agent (`wrist`), for
# policies over several cameras.
TWO_CAMERA_SPEC = dataclasses.replace(
    IMAGE_SPEC,
    name="pusht-2cam",
    gym_id="vqbet/PushTTwoCamera-v0",
    description="PushT seen by two cameras: the 96x96 frame, a view on the agent, its position",
    options={"obs_mode": "two-camera"},
)

SPECS = (SPEC, IMAGE_SPEC, TWO_CAMERA_SPEC)
