from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vqbet_cli.data.store import EpisodeStore

TINY_CONFIG = """\
tokenizer:
  chunk: 2
  layers: 2
  codebook_size: 4
  latent_dim: 8
  hidden_dim: 16
  steps: 30
  batch_size: 64
  holdout_fraction: 0.2
policy:
  obs_window: 3
  n_layer: 1
  n_head: 2
  n_embd: 16
  head_hidden: 16
  dropout: 0.1
train:
  steps: 20
  batch_size: 16
  warmup_steps: 2
  checkpoint_every: 10
  log_every: 5
"""


@pytest.fixture(autouse=True)
def _idle_machine(run_queue) -> None:
    """Training here sees an idle machine: on a loaded one, the note on busy cores would
    come before the one-line errors these tests check."""
    run_queue(1)


def make_store(
    path: Path, obs_dim: int = 20, action_dim: int = 2, episodes: int = 6, seed: int = 0
) -> Path:
    """Smooth random trajectories: actions that drift, observations that follow them."""
    rng = np.random.default_rng(seed)
    with EpisodeStore.create(
        path, env="pusht", fps=10, obs_keys=["obs"], action_keys=["action"]
    ) as store:
        for _ in range(episodes):
            length = int(rng.integers(15, 30))
            actions = 256 + np.cumsum(rng.normal(0, 5, (length, action_dim)), axis=0)
            obs = np.concatenate([np.tile(actions, obs_dim // action_dim)], axis=1)[:, :obs_dim]
            obs = obs + rng.normal(0, 1, obs.shape)
            store.append_episode(
                {"obs": obs.astype(np.float32), "action": actions.astype(np.float32)}
            )
    return path


def interrupt_after_checkpoint(monkeypatch: pytest.MonkeyPatch, stop: int) -> None:
    """Make training raise KeyboardInterrupt right after writing its checkpoint at `stop`,
    as a Ctrl-C there would; later checkpoints are written normally."""
    import vqbet_cli.train.loop as loop

    real_save = loop.save_checkpoint

    def save_then_stop(folder: Path, step: int, *args: Any, **kwargs: Any) -> Path:
        path = real_save(folder, step, *args, **kwargs)
        if step == stop:
            monkeypatch.setattr(loop, "save_checkpoint", real_save)
            raise KeyboardInterrupt
        return path

    monkeypatch.setattr(loop, "save_checkpoint", save_then_stop)
