from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.envs.replay import replay_store
from vqbet_cli.errors import DataError, UnknownNameError

# Episodes whose first recorded state has the agent inside the block: their first step
# resolves a deep overlap whose outcome depends on velocities the recording does not keep.
OVERLAPPING_START_EPISODES = {50, 186}


def test_recorded_actions_retrace_the_recorded_blocks(pusht_zarr: Path) -> None:
    report = replay_store(EpisodeStore.open(pusht_zarr), "pusht")
    summary = report.summary()
    assert summary["episodes"] == 206
    assert summary["median_block_err_px"] < 0.01
    assert summary["p95_block_err_px"] < 0.1
    assert abs(summary["median_final_coverage"] - 0.897) < 0.01
    worst = {w["episode"] for w in summary["worst_episodes"][:2]}
    assert worst == OVERLAPPING_START_EPISODES
    others = np.delete(report.block_err_px, sorted(OVERLAPPING_START_EPISODES))
    assert others.max() < 0.01
    # What the README states: every demo but those two ends within 0.002 px.
    assert summary["matching_tolerance_px"] == 0.002
    assert summary["matching_episodes"] == 206 - len(OVERLAPPING_START_EPISODES)


def test_replay_refuses_nan_actions(tmp_path: Path, pusht_subset: Path) -> None:
    import zarr

    group = zarr.open_group(str(pusht_subset), mode="r")
    from tests.conftest import write_dp_store

    arrays = {k: group[f"data/{k}"][:] for k in ("state", "action")}
    arrays["action"][7, 0] = np.nan
    path = write_dp_store(tmp_path / "nan.zarr", arrays, group["meta/episode_ends"][:])
    with pytest.raises(DataError, match="NaN or inf at step 7"):
        replay_store(EpisodeStore.open(path), "pusht")


def test_replay_needs_the_recorded_state(tmp_path: Path) -> None:
    from tests.conftest import write_dp_store

    path = write_dp_store(
        tmp_path / "s.zarr", {"action": np.zeros((4, 2), np.float32)}, np.array([4])
    )
    with pytest.raises(DataError, match="needs data/state"):
        replay_store(EpisodeStore.open(path), "pusht")


def test_unknown_environment(pusht_subset: Path) -> None:
    with pytest.raises(UnknownNameError, match="unknown environment 'pushq'.*pusht"):
        replay_store(EpisodeStore.open(pusht_subset), "pushq")


def test_env_without_a_replay_check_says_it_is_not_available(tmp_path: Path, cli) -> None:
    from vqbet_cli.collect.episodes import collect_episodes

    collect_episodes("blockpush", tmp_path / "bp.zarr", 1)
    result = cli("data", "replay", str(tmp_path / "bp.zarr"), "--env", "blockpush")
    assert result.code == 69
    assert result.stderr.strip().splitlines() == [
        "error: environment 'blockpush' has no replay check in this version"
    ]
