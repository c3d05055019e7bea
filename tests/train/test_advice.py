from __future__ import annotations

import numpy as np

from vqbet_cli.data.demonstrations import Demonstrations
from vqbet_cli.train.advice import SHARED_START_RATIO, shared_start_warning, start_spread


def _demos(start_noise: float, episodes: int = 8, length: int = 40) -> Demonstrations:
    """Episodes that leave a start state (shared up to `start_noise`) in random directions."""
    rng = np.random.default_rng(0)
    parts = []
    for _ in range(episodes):
        start = rng.normal(0, start_noise, 3)
        steps = np.vstack([np.zeros((1, 3)), rng.normal(0, 1, (length - 1, 3))])
        parts.append(start + np.cumsum(steps, axis=0))
    obs = np.concatenate(parts).astype(np.float32)
    ends = np.arange(1, episodes + 1, dtype=np.int64) * length
    return Demonstrations(obs, obs[:, :2].copy(), ends, "f", None, "mem")


def test_one_shared_start_warns_for_sampled_code_offsets_only() -> None:
    demos, episodes = _demos(start_noise=0.0), np.arange(8)
    assert start_spread(demos, episodes) < SHARED_START_RATIO
    warning = shared_start_warning(demos, episodes, offset=True, offset_codes="sampled")
    assert warning is not None and warning.startswith("warning: ")
    assert 'offset_codes: "true"' in warning
    assert shared_start_warning(demos, episodes, offset=True, offset_codes="true") is None
    assert shared_start_warning(demos, episodes, offset=False, offset_codes="sampled") is None


def test_starts_as_spread_as_the_data_do_not_warn() -> None:
    demos, episodes = _demos(start_noise=10.0), np.arange(8)
    assert start_spread(demos, episodes) > SHARED_START_RATIO
    assert shared_start_warning(demos, episodes, offset=True, offset_codes="sampled") is None


def test_a_single_episode_or_constant_data_has_no_measurable_spread() -> None:
    demos = _demos(start_noise=0.0)
    assert start_spread(demos, np.arange(1)) == float("inf")
    flat = Demonstrations(
        np.zeros_like(demos.obs), demos.actions, demos.episode_ends, "f", None, "m"
    )
    assert shared_start_warning(flat, np.arange(8), offset=True, offset_codes="sampled") is None
