"""Batched evaluation gives exactly what one-at-a-time evaluation gives."""

from __future__ import annotations

import numpy as np
import pytest

from vqbet_cli.artifacts.loader import load_policy
from vqbet_cli.envs.registry import make_env
from vqbet_cli.errors import UsageError, VqbetError
from vqbet_cli.evaluate import envgroup
from vqbet_cli.evaluate.envgroup import EnvGroup
from vqbet_cli.evaluate.rollouts import Timing, run_episodes, summarise


@pytest.fixture(scope="module")
def blockpush_policy():
    return load_policy("zoo:blockpush", dtype="float64")  # rows independent of the batch


def _trace(episodes):
    return [
        (e.summary(), np.stack(e.actions).tobytes(), np.stack(e.obs).tobytes()) for e in episodes
    ]


def test_batched_equals_sequential_and_workers(blockpush_policy) -> None:
    seeds = list(range(500, 506))
    batched = run_episodes(blockpush_policy, "blockpush", seeds, record=True, batch_size=6)
    sequential = run_episodes(blockpush_policy, "blockpush", seeds, record=True, batch_size=1)
    workers = run_episodes(
        blockpush_policy, "blockpush", seeds, record=True, batch_size=4, workers=2
    )
    default = run_episodes(blockpush_policy, "blockpush", seeds, record=True)  # what fits
    assert _trace(batched) == _trace(sequential) == _trace(workers) == _trace(default)
    assert summarise("blockpush", seeds, batched) == summarise("blockpush", seeds, sequential)
    # The episodes really differ in length, so rows dropped out mid-batch.
    assert len({e.steps for e in batched}) > 1


def test_pusht_batched_equals_sequential() -> None:
    policy = load_policy("zoo:pusht", dtype="float64")
    seeds = [100000, 100001, 100002]
    a = run_episodes(policy, "pusht", seeds, batch_size=3)
    b = run_episodes(policy, "pusht", seeds, batch_size=1)
    assert [e.summary() for e in a] == [e.summary() for e in b]


def test_sampling_seed_changes_the_draws(blockpush_policy) -> None:
    from dataclasses import replace

    seeds = [600, 601]
    first = run_episodes(blockpush_policy, "blockpush", seeds, record=True)
    blockpush_policy.sampling = replace(blockpush_policy.sampling, seed=1)
    try:
        second = run_episodes(blockpush_policy, "blockpush", seeds, record=True)
    finally:
        blockpush_policy.sampling = replace(blockpush_policy.sampling, seed=0)
    assert _trace(first) != _trace(second)


def test_timing_and_progress_are_reported(blockpush_policy) -> None:
    seen: list[tuple[int, int]] = []
    timing = Timing()
    run_episodes(
        blockpush_policy,
        "blockpush",
        [700, 701, 702],
        batch_size=2,
        timing=timing,
        progress=lambda done, total: seen.append((done, total)),
    )
    assert timing.policy_s > 0 and timing.env_s > 0
    assert seen[-1] == (3, 3)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_policy_rows_do_not_depend_on_their_neighbours(blockpush_policy) -> None:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, blockpush_policy.obs_dim)).astype(np.float32)
    blockpush_policy.reset(5, keys=[10, 11, 12, 13, 14])
    together = blockpush_policy.act_batch(obs)
    for row in range(5):
        blockpush_policy.reset(1, keys=[10 + row])
        alone = blockpush_policy.act_batch(obs[row : row + 1])
        assert np.array_equal(alone[0], together[row])


def test_keep_rows_continues_the_kept_streams(blockpush_policy) -> None:
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(3, blockpush_policy.obs_dim)).astype(np.float32)
    blockpush_policy.reset(3, keys=[1, 2, 3])
    blockpush_policy.act_batch(obs)
    blockpush_policy.keep_rows([2, 0])
    kept = blockpush_policy.act_batch(obs[[2, 0]])
    blockpush_policy.reset(1, keys=[3])
    blockpush_policy.act_batch(obs[2:3])
    alone = blockpush_policy.act_batch(obs[2:3])
    assert np.array_equal(kept[0], alone[0])


def test_negative_seeds_are_refused_before_any_environment_starts(blockpush_policy) -> None:
    with pytest.raises(VqbetError, match=r"episode seeds must be >= 0 \(got -3\)"):
        run_episodes(blockpush_policy, "blockpush", [4, -3])


def test_worker_failures_are_reported() -> None:
    with EnvGroup("blockpush", 2, workers=2) as envs:
        envs.reset([0, 1])
        with pytest.raises(VqbetError, match="environment worker failed"):
            envs.step([0, 1], np.full((2, 2), np.nan))


def test_rendering_keeps_one_frame_per_step(blockpush_policy) -> None:
    (episode,) = run_episodes(blockpush_policy, "blockpush", [800], record=True, render_size=32)
    assert len(episode.frames) == episode.steps + 1
    assert episode.frames[0].shape == (32, 32, 3)
    assert len(episode.codes) == len(episode.scores) == episode.steps


def test_traced_sampling_graph_equals_the_eager_modules() -> None:
    seeds = [900, 901, 902]
    fast = load_policy("zoo:blockpush", dtype="float64")
    eager = load_policy("zoo:blockpush", dtype="float64")
    eager.fast = False
    a = run_episodes(fast, "blockpush", seeds, record=True)
    b = run_episodes(eager, "blockpush", seeds, record=True)
    assert fast.compiled_graph is not None and eager.compiled_graph is None
    assert _trace(a) == _trace(b)


def test_each_batch_is_closed_before_the_next_is_made(blockpush_policy, monkeypatch) -> None:
    made: list[object] = []
    closed: set[int] = set()
    open_when_made: list[int] = []

    def make_tracked(name: str, **kwargs: object) -> object:
        env = make_env(name, **kwargs)
        close = env.close

        def tracked_close() -> None:
            closed.add(id(env))
            close()

        env.close = tracked_close
        open_when_made.append(sum(id(e) not in closed for e in made))
        made.append(env)
        return env

    monkeypatch.setattr(envgroup, "make_env", make_tracked)
    run_episodes(blockpush_policy, "blockpush", [1, 2, 3, 4, 5], batch_size=2)
    assert open_when_made == [0, 1, 0, 1, 0]  # only the batch being made is open
    assert closed == {id(e) for e in made}


def test_a_closed_group_holds_no_environment_and_refuses_steps() -> None:
    group = EnvGroup("blockpush", 2)
    envs = group._local
    group.close()
    assert envs is not None and envs.envs == {}
    with pytest.raises(VqbetError, match="closed"):
        group.reset([0, 1])


def test_record_can_keep_only_the_observations(blockpush_policy) -> None:
    seeds = [300, 301]
    everything = run_episodes(blockpush_policy, "blockpush", seeds, record=True)
    obs_only = run_episodes(blockpush_policy, "blockpush", seeds, record=("obs",))
    for full, slim in zip(everything, obs_only, strict=True):
        assert np.array_equal(np.stack(full.obs), np.stack(slim.obs))
        assert len(full.rewards) == len(full.codes) == full.steps
        assert not (slim.actions or slim.codes or slim.scores or slim.rewards or slim.states)
        assert slim.summary() == full.summary()
    with pytest.raises(UsageError, match="cannot record"):
        run_episodes(blockpush_policy, "blockpush", seeds, record=("pixels",))
