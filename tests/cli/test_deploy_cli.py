from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from vqbet_cli.data.validate import validate_store

# A generous watchdog: these tests check the loop and its records, and on a loaded machine
# the first step (which builds the policy's inference graph) can exceed the default 0.5 s.
SIM = ["deploy", "--robot", "sim:pusht", "--policy", "zoo:pusht", "--hz", "100", "--yes"]
SIM += ["--watchdog", "10"]


def test_deploy_in_sim_records_a_valid_store_and_reports(cli, tmp_path: Path) -> None:
    rec = tmp_path / "rec.zarr"
    result = cli(*SIM, "--episodes", "2", "--max-steps", "8", "--record", rec, "--json")
    assert result.code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["episodes"] == 2 and report["steps"] == 16
    # Every step sends, except that a late step (a loaded machine at 100 Hz) holding before
    # anything was sent has nothing to resend: at most one unsent step per deadline miss.
    assert 16 - report["deadline_misses"] <= report["sent"] <= 16
    assert [e["seed"] for e in report["per_episode"]] == [100000, 100001]
    assert report["per_episode"][0]["reason"] == "max_steps"
    assert {"p50", "p99"} <= set(report["inference_ms"]) and "final_coverage" in report[
        "env_metrics"
    ]
    assert report["recording"] == str(rec)
    # One robot, float32 on the CPU: onnxruntime serves it (the test extra installs it).
    assert report["inference_dtype"] == "float32"
    assert report["inference_backend"] == "onnxruntime"
    assert validate_store(rec) == []
    # A second run does not overwrite the recording without --force.
    before = sorted(p.name for p in rec.rglob("*"))
    again = cli(*SIM, "--max-steps", "3", "--record", rec)
    assert again.code == 5 and again.stderr.count("\n") == 1
    assert sorted(p.name for p in rec.rglob("*")) == before
    assert cli(*SIM, "--max-steps", "3", "--record", rec, "--force").code == 0


def test_stretch_without_its_package_names_what_is_missing(
    cli, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "stretch_body", None)  # as on a machine without it
    result = cli("deploy", "--robot", "stretch", "--policy", "zoo:pusht", "--yes")
    assert result.code == 7
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert "stretch_body" in result.stderr and "pip install" in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "sim:nowhere", "--policy", "zoo:pusht"], "unknown robot"),
        (["--robot", "sim:pusht", "--policy", "zoo:blockpush"], "does not fit"),
        (["--robot", "sim:pusht", "--policy", "zoo:pusht", "--hz", "0"], "--hz"),
        (["--robot", "sim:pusht", "--policy", "zoo:pusht", "--on-miss", "pray"], "--on-miss"),
        (["--robot", "sim:pusht", "--policy", "zoo:pusht", "--action-horizon", "9"], "horizon"),
        (["--robot", "sim:pusht", "--policy", "zoo:pusht", "--dtype", "half"], "inference dtype"),
    ],
)
def test_bad_requests_fail_in_one_line(cli, args: list[str], message: str) -> None:
    result = cli("deploy", *args, "--yes")
    assert result.code == 2
    assert result.stderr.count("\n") == 1 and message in result.stderr


def test_dry_run_sends_nothing(cli, tmp_path: Path) -> None:
    result = cli(*SIM, "--max-steps", "4", "--dry-run", "--json")
    assert result.code == 0
    assert json.loads(result.stdout)["sent"] == 0


def test_deploy_in_float32_says_so_in_its_report_and_recording(cli, tmp_path: Path) -> None:
    from vqbet_cli.data.store import EpisodeStore

    rec = tmp_path / "rec.zarr"
    result = cli(*SIM, "--max-steps", "4", "--dtype", "float32", "--record", rec, "--json")
    assert result.code == 0, result.stderr
    assert json.loads(result.stdout)["inference_dtype"] == "float32"
    assert EpisodeStore.open(rec).attrs["inference_dtype"] == "float32"


# Each fault's exit code through the command line, and the steps its recording keeps: all
# before the faulty reading (3 episodes of 4 steps; the fault is at reading 5).
FAULT_EXITS = [
    ({"kind": "raise", "at": 5}, 7, "the driver failed while reading", 5),
    ({"kind": "stall", "at": 5, "seconds": 3.0}, 7, "watchdog", 5),
    ({"kind": "nan", "at": 5}, 7, "non-finite reading", 5),
    # Stale readings 5 and 6 are recorded; the third in a row is more than --max-stale 2.
    ({"kind": "drop_frames", "at": 5, "count": 30}, 7, "3 stale readings in a row", 7),
    ({"kind": "runstop", "at": 5, "count": 2}, 0, "", 12),
    ({"kind": "sigterm", "at": 5}, 130, "interrupted", 5),
    ({"kind": "kill_recorder", "at": 5}, 74, "the recording process ended (killed by SIGKILL)", 5),
]


@pytest.mark.parametrize(
    ("fault", "code", "message", "steps"), FAULT_EXITS, ids=[f[0]["kind"] for f in FAULT_EXITS]
)
def test_each_injected_fault_has_its_exit_code_and_a_valid_recording(
    cli, tmp_path: Path, fault: dict, code: int, message: str, steps: int
) -> None:
    import yaml

    from vqbet_cli.data.store import EpisodeStore

    config = tmp_path / "faults.yaml"
    config.write_text(yaml.safe_dump({"driver": {"faults": [fault]}}))
    rec = tmp_path / "rec.zarr"
    args = [*SIM[:-1], "1.0", "--robot-config", config, "--record", rec]
    result = cli(*args, "--episodes", "3", "--max-steps", "4", "--max-stale", "2")
    assert result.code == code, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    if code:
        assert result.stderr.count("error:") == 1
    assert validate_store(rec) == []
    assert EpisodeStore.open(rec).n_steps == steps


def test_a_killed_deployment_leaves_the_episodes_it_finished_in_place(tmp_path: Path) -> None:
    """SIGKILL of `vqbet deploy` itself: the recording's child closes the store."""
    import subprocess
    import time

    import yaml

    from vqbet_cli.data.store import EpisodeStore

    config = tmp_path / "faults.yaml"
    config.write_text(yaml.safe_dump({"driver": {"faults": [{"kind": "sigkill", "at": 9}]}}))
    rec = tmp_path / "rec.zarr"
    args = [*SIM, "--robot-config", config, "--record", rec, "--episodes", "4", "--max-steps", "4"]
    done = subprocess.run(
        [sys.executable, "-m", "vqbet_cli", *map(str, args)], capture_output=True, timeout=120
    )
    assert done.returncode == -9
    for _ in range(100):  # the child finishes on its own, after its parent is gone
        if rec.exists():
            break
        time.sleep(0.1)
    assert validate_store(rec) == []
    assert list(EpisodeStore.open(rec).lengths) == [4, 4]
    assert not list(tmp_path.glob(".rec.zarr.*"))  # no temporary folder left behind


def test_duration_ends_the_run_between_episodes(cli) -> None:
    result = cli(*SIM, "--episodes", "500", "--max-steps", "3", "--duration", "0.5", "--json")
    assert result.code == 0, result.stderr
    report = json.loads(result.stdout)
    assert 1 <= report["episodes"] < 500
    assert all(e["steps"] == 3 for e in report["per_episode"])  # none cut short
    assert cli(*SIM, "--duration", "0").code == 2
