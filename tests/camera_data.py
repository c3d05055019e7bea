"""Small episode stores observed through cameras, recorded from the PushT image envs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.registry import make_env

TINY_CAMERA_CONFIG = """\
tokenizer: {chunk: 2, layers: 2, codebook_size: 4, latent_dim: 8, hidden_dim: 16,
            steps: 30, batch_size: 64, holdout_fraction: 0.0}
policy: {obs_window: 2, n_layer: 1, n_head: 2, n_embd: 16, head_hidden: 16}
observation:
  encoder: {feature_dim: 8, crop: 88, channels: [4, 8, 8, 8]}
train: {steps: 300, batch_size: 8, checkpoint_every: 150, log_every: 50, warmup_steps: 10}
"""


def make_camera_store(
    path: Path, env: str = "pusht-2cam", episodes: int = 3, steps: int = 20, seed: int = 0
) -> Path:
    """Episodes of `env` (a PushT camera env) under a smooth random walk of targets, stored
    with every observation part under its name, the keypoint state as `obs`."""
    rng = np.random.default_rng(seed)
    sim = make_env(env)
    keypoints = make_env("pusht")
    with EpisodeStore.create(
        path,
        env=env,
        fps=10,
        obs_keys=["obs"],
        action_keys=["action"],
        image_keys=[k for k in ("img", "wrist") if k in sim.observation_space.spaces],
    ) as store:
        for episode in range(episodes):
            obs, _ = sim.reset(seed=seed + episode)
            key_obs, _ = keypoints.reset(seed=seed + episode)
            target = obs["agent_pos"].astype(np.float64)
            rows: dict[str, list[np.ndarray]] = {name: [] for name in (*obs, "obs", "action")}
            for _ in range(steps):
                target = np.clip(target + rng.normal(0, 15, 2), 20, 490)
                for name, value in obs.items():
                    rows[name].append(value)
                rows["obs"].append(key_obs)
                rows["action"].append(target.astype(np.float32))
                obs, *_ = sim.step(target)
                key_obs, *_ = keypoints.step(target)
            store.append_episode({name: np.stack(values) for name, values in rows.items()})
    return path
