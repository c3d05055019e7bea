"""The default evaluation batch fits in memory."""

from __future__ import annotations

from pathlib import Path

import pytest

from vqbet_cli.envs.registry import ENVS, get_spec
from vqbet_cli.evaluate.budget import (
    ENV_BUDGET_MB,
    MAX_BATCH,
    available_memory_mb,
    default_batch_size,
    env_budget_mb,
)


def test_every_registered_environment_states_its_memory_cost() -> None:
    for spec in ENVS.values():
        assert spec.memory_mb is not None and spec.memory_mb > 0, spec.name


@pytest.mark.parametrize("budget_mb", [None, 4096.0, ENV_BUDGET_MB, 1000.0, 300.0, 65.0])
def test_the_default_kitchen_batch_fits_the_budget(budget_mb: float | None) -> None:
    budget = env_budget_mb() if budget_mb is None else budget_mb
    for episodes in (1, 7, 50, 100, 1000):
        batch = default_batch_size("kitchen", episodes, budget_mb)
        assert 1 <= batch <= min(episodes, MAX_BATCH)
        assert batch * get_spec("kitchen").memory_mb <= budget


def test_the_100_episode_kitchen_evaluation_runs_in_four_even_batches() -> None:
    # 2048 MB fits 31 kitchens: 4 batches for 100 episodes, evened out to 25 each.
    assert default_batch_size("kitchen", 100, ENV_BUDGET_MB) == 25


def test_a_budget_too_small_for_one_environment_still_runs_one() -> None:
    assert default_batch_size("kitchen", 100, budget_mb=10.0) == 1


def test_light_environments_are_capped_by_the_batch_limit_and_evened_out() -> None:
    assert default_batch_size("pusht", 20) == 20
    assert default_batch_size("pusht", 100) == MAX_BATCH
    assert default_batch_size("blockpush", 51) == 26  # 26 + 25, not 50 + 1


def test_the_budget_is_at_most_half_the_available_memory() -> None:
    assert env_budget_mb(available_mb=1000.0) == 500.0
    assert env_budget_mb(available_mb=100_000.0) == ENV_BUDGET_MB


def test_available_memory_is_read_from_meminfo(tmp_path: Path) -> None:
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:  8000000 kB\nMemAvailable:  2097152 kB\n")
    assert available_memory_mb(meminfo) == 2048.0
    assert available_memory_mb(tmp_path / "missing") is None
