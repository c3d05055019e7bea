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
    assert report["inference_dtype"] == "float64"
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
