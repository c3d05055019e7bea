from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.data.validate import validate_store
from vqbet_cli.robots.faults import kill_recorder
from vqbet_cli.robots.recorder import BackgroundRecording
from vqbet_cli.robots.recording import RecordingError, StepLog


def _steps(n: int, start: float = 0.0) -> list[StepLog]:
    return [
        StepLog(
            obs=np.full(3, start + i, dtype=np.float32),
            policy_action=np.zeros(2),
            action=np.zeros(2),
            sent=True,
            timestamp=0.1 * i,
            inference_ms=1.0,
            period_ms=100.0,
            limit_hits=0,
            late=False,
        )
        for i in range(n)
    ]


def _meta(seed: int) -> dict:
    return {"seed": np.int64(seed)}


def test_episodes_written_in_the_child_arrive_in_order(tmp_path: Path) -> None:
    recording = BackgroundRecording(tmp_path / "r.zarr", env="x", hz=10, force=False, attrs={})
    for seed in range(3):
        recording.add_episode(_steps(4 + seed, start=10 * seed), _meta(seed))
    assert recording.close() == tmp_path / "r.zarr"
    store = EpisodeStore.open(tmp_path / "r.zarr")
    assert list(store.lengths) == [4, 5, 6] and list(store.meta("seed")) == [0, 1, 2]
    assert store.read("obs")[4, 0] == 10.0 and validate_store(tmp_path / "r.zarr") == []


def test_episodes_given_after_the_child_died_are_written_here(tmp_path: Path) -> None:
    recording = BackgroundRecording(tmp_path / "r.zarr", env="x", hz=10, force=False, attrs={})
    recording.add_episode(_steps(4), _meta(0))
    kill_recorder()
    with pytest.raises(RecordingError, match="killed by SIGKILL"):  # the loop stops the robot
        recording.add_episode(_steps(2), _meta(1))
    recording.add_episode(_steps(3), _meta(2))
    recording.close()
    store = EpisodeStore.open(tmp_path / "r.zarr")
    assert list(store.lengths) == [4, 2, 3] and list(store.meta("seed")) == [0, 1, 2]


def test_a_script_without_a_main_guard_is_told_why_the_child_cannot_start(
    tmp_path: Path,
) -> None:
    script = tmp_path / "deploy_script.py"
    script.write_text(
        textwrap.dedent(
            f"""
            from pathlib import Path
            from vqbet_cli.robots.recorder import BackgroundRecording
            BackgroundRecording(Path({str(tmp_path / "r.zarr")!r}), env="x", hz=10,
                                force=False, attrs={{}})
            """
        )
    )
    done = subprocess.run([sys.executable, str(script)], capture_output=True, timeout=120)
    assert done.returncode != 0
    assert b"if __name__ == '__main__':" in done.stderr
    assert not list(tmp_path.glob(".r.zarr.*"))  # its temporary folder is gone


def test_a_close_that_fails_keeps_the_episodes_already_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    from vqbet_cli.robots.recording import DeployRecording

    recording = BackgroundRecording(tmp_path / "r.zarr", env="x", hz=10, force=False, attrs={})
    kill_recorder()
    with pytest.raises(RecordingError):  # taken over: written here
        recording.add_episode(_steps(4), _meta(0))

    def full_disk(self: DeployRecording) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(DeployRecording, "close", full_disk)
    with pytest.raises(OSError, match="No space left"):
        recording.close()
    # Closed, so the command line does not discard it: the episode stays on disk.
    assert recording.closed
    (partial,) = tmp_path.glob(".r.zarr.*.partial")
    assert EpisodeStore.open(partial).n_episodes == 1
