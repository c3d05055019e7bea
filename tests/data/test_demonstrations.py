from __future__ import annotations

import numpy as np
import torch

from vqbet_cli.data.demonstrations import (
    BatchSampler,
    chunk_indices,
    episode_pool,
    policy_indices,
    split_episodes,
    step_windows,
)

ENDS = np.array([4, 7])  # episodes of 4 and 3 steps


def test_policy_windows_pad_the_first_observation_and_the_last_action() -> None:
    windows = step_windows(ENDS, np.array([0, 1]))
    assert windows.tolist() == [[0, 0], [0, 1], [0, 2], [0, 3], [1, 0], [1, 1], [1, 2]]
    obs_idx, act_idx = policy_indices(ENDS, windows, obs_window=3, chunk=2)
    # The window ending at the first step of episode 1 repeats that step (global 4).
    assert obs_idx[4].tolist() == [4, 4, 4]
    assert obs_idx[3].tolist() == [1, 2, 3]
    # Each position's chunk starts at that position's step; past the end the last repeats.
    assert act_idx[3].tolist() == [[1, 2], [2, 3], [3, 3]]
    assert act_idx[6].tolist() == [[4, 5], [5, 6], [6, 6]]
    # Nothing crosses into the neighbouring episode.
    assert obs_idx[:4].max() <= 3 and act_idx[:4].max() <= 3 and act_idx[4:].min() >= 4


def test_tokenizer_chunks_start_at_every_step() -> None:
    idx = chunk_indices(ENDS, step_windows(ENDS, np.array([1])), 3)
    assert idx.tolist() == [[4, 5, 6], [5, 6, 6], [6, 6, 6]]


def test_episode_split_is_fixed_by_the_seed_and_disjoint() -> None:
    train, hold = split_episodes(20, 0.1, seed=3)
    assert len(hold) == 2 and len(train) == 18 and not set(train) & set(hold)
    assert split_episodes(20, 0.1, seed=3)[1].tolist() == hold.tolist()
    assert len(split_episodes(20, 0.0, seed=3)[1]) == 0


def test_sampler_state_round_trip_continues_the_same_sequence() -> None:
    a = BatchSampler(10, 4, seed=1)
    for _ in range(3):
        a.next()
    state = a.state()
    expected = [a.next().tolist() for _ in range(4)]
    b = BatchSampler(10, 4, seed=99)
    b.load_state(state)
    assert [b.next().tolist() for _ in range(4)] == expected
    assert all(len(batch) == 4 for batch in expected)
    assert torch.is_tensor(state["generator"])


def test_episode_pool_is_a_seeded_subset_that_both_stages_split_alike() -> None:
    assert np.array_equal(episode_pool(10, 1.0, 0), np.arange(10))
    half = episode_pool(10, 0.5, 3)
    assert len(half) == 5 and np.array_equal(half, np.sort(np.unique(half)))
    assert np.array_equal(half, episode_pool(10, 0.5, 3))
    assert not np.array_equal(half, episode_pool(10, 0.5, 4))
    train, hold = split_episodes(10, 0.2, 0, half)
    assert set(train) | set(hold) == set(half) and len(hold) == 1
