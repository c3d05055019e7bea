"""`vqbet eval` writes metrics, plots and a report; `--compare`; `vqbet rollout --video`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_queue) -> Path:
    monkeypatch.chdir(tmp_path)
    # An idle machine: on a loaded one, the note on busy cores comes before the one-line
    # errors these tests check.
    run_queue(1)
    return tmp_path


def _eval_folders(root: Path) -> list[Path]:
    return sorted(p for p in (root / "eval" / "zoo-blockpush").iterdir() if p.is_dir())


def test_eval_writes_report_plots_and_outcomes(cli, in_tmp: Path) -> None:
    from vqbet_cli.collect.episodes import collect_episodes

    collect_episodes("blockpush", in_tmp / "demos.zarr", 8, seed=0)
    result = cli(
        "eval", "--policy", "zoo:blockpush", "--episodes", "3", "--data", "demos.zarr", "--json"
    )
    assert result.code == 0, result.stderr
    shown = json.loads(result.stdout)
    assert sum(shown["data_outcomes"].values()) == 8
    assert shown["data_entropy_bits"] > 0
    assert set(shown) >= {"outcomes", "entropy_bits", "p1", "p2", "policy_s", "env_s"}
    assert shown["batch"] == 3  # the default: every episode at once, when they fit
    (folder,) = _eval_folders(in_tmp)
    names = {p.name for p in folder.iterdir()}
    assert names == {
        "metrics.json",
        "report.md",
        "trajectories.png",
        "data_vs_policy.png",
        "scores.png",
    }
    report = (folder / "report.md").read_text()
    assert shown["policy_hash"] in report


def test_eval_compare_prints_differences(cli, in_tmp: Path) -> None:
    for seed in ("100000", "100003"):
        result = cli(
            "eval", "--policy", "zoo:blockpush", "--episodes", "2", "--seed", seed, "--no-plots"
        )
        assert result.code == 0, result.stderr
    a, b = _eval_folders(in_tmp)
    result = cli("eval", "--compare", str(a), str(b / "metrics.json"), "--json")
    assert result.code == 0, result.stderr
    rows = {row["metric"]: row for row in json.loads(result.stdout)["metrics"]}
    ma = json.loads((a / "metrics.json").read_text())
    mb = json.loads((b / "metrics.json").read_text())
    assert rows["p1"]["diff"] == pytest.approx(mb["p1"]["mean"] - ma["p1"]["mean"])


def test_eval_compare_of_a_missing_evaluation_is_one_line(cli, in_tmp: Path) -> None:
    result = cli("eval", "--compare", "nope", "nope2")
    assert result.code == 4
    assert len(result.stderr.strip().splitlines()) == 1


def test_rollout_writes_a_gif(cli, in_tmp: Path) -> None:
    from PIL import Image

    result = cli("rollout", "--policy", "zoo:blockpush", "--video", "bp.gif", "--size", "48")
    assert result.code == 0, result.stderr
    with Image.open(in_tmp / "bp.gif") as gif:
        assert gif.size == (48, 48) and gif.n_frames > 10
    # An existing video is not replaced without --force.
    again = cli("rollout", "--policy", "zoo:blockpush", "--video", "bp.gif")
    assert again.code == 5


def test_rollout_refuses_an_output_it_cannot_write_before_rolling_out(cli, in_tmp: Path) -> None:
    (in_tmp / "a-file").write_text("")
    result = cli("rollout", "--policy", "zoo:blockpush", "--out", "a-file/r.zarr")
    assert result.code == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("error: a-file/r.zarr: cannot write in") and "Not a directory" in line
    assert "rolling out" not in result.stderr


def test_rollout_needs_an_output(cli, in_tmp: Path) -> None:
    result = cli("rollout", "--policy", "zoo:blockpush")
    assert result.code == 2
    bad = cli("rollout", "--policy", "zoo:blockpush", "--video", "x.avi")
    assert bad.code == 2 and "gif" in bad.stderr


def test_eval_in_float32_says_so_in_its_metrics(cli, in_tmp: Path) -> None:
    result = cli(
        "eval", "--policy", "zoo:blockpush", "--episodes", "2", "--dtype", "float32", "--no-plots"
    )
    assert result.code == 0, result.stderr
    (folder,) = _eval_folders(in_tmp)
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["inference_dtype"] == "float32" and metrics["latency_ms_p50"] > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("eval", "--episodes", "1", "--seed", "-1"), "--seed must be >= 0"),
        (("eval", "--episodes", "1", "--sample-seed", "-1"), "--sample-seed must be >= 0"),
        (("eval", "--episodes", "1", "--threads", "0"), "--threads must be >= 1"),
        (("eval", "--episodes", "1", "--temperature", "nan"), "temperature must be a finite"),
        (("rollout", "--out", "r.zarr", "--seed", "-1"), "--seed must be >= 0"),
        (("rollout", "--out", "r.zarr", "--episodes", "0"), "--episodes must be >= 1"),
        (("rollout", "--out", "r.zarr", "--threads", "0"), "--threads must be >= 1"),
        (("eval", "--episodes", "1", "--dtype", "half"), "unknown inference dtype 'half'"),
        (("rollout", "--out", "r.zarr", "--dtype", "half"), "unknown inference dtype 'half'"),
    ],
)
def test_a_seed_count_or_temperature_out_of_range_is_one_line(
    cli, in_tmp: Path, args: tuple[str, ...], message: str
) -> None:
    result = cli(*args, "--policy", "zoo:blockpush")
    assert result.code == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"error: {message}")
    assert not (in_tmp / "r.zarr").exists() and not (in_tmp / "eval").exists()


def test_the_command_line_default_dtype_is_the_library_default() -> None:
    from vqbet_cli.cli.common import DEFAULT_DTYPE
    from vqbet_cli.models.policy import DEFAULT_INFERENCE_DTYPE

    assert DEFAULT_DTYPE == DEFAULT_INFERENCE_DTYPE


@pytest.fixture
def tiny_run(cli, in_tmp: Path, tiny_data: Path, tiny_config: Path, monkeypatch):
    """A tiny PushT run (checkpoints at steps 10 and 20), its episodes cut short."""
    from tests.train.test_eval_every import use_short_pusht

    use_short_pusht(monkeypatch)
    args = ["--data", tiny_data, "--run", "runs/tiny", "--config", tiny_config, "--device", "cpu"]
    result = cli("train", *args)
    assert result.code == 0, result.stderr
    return Path("runs/tiny")


def test_eval_checkpoint_all_ranks_every_kept_checkpoint_on_the_same_seeds(
    cli, tiny_run: Path
) -> None:
    import shutil

    from vqbet_cli.artifacts.policy import save_checkpoint_policy

    # A best policy (step 10) whose checkpoint is no longer kept is compared too.
    save_checkpoint_policy(tiny_run, 10, tiny_run / "policy" / "best")
    shutil.rmtree(tiny_run / "policy" / "checkpoints" / "step_0000010")
    args = ["--run", tiny_run, "--checkpoint", "all", "--env", "pusht", "--episodes", "2"]
    result = cli("eval", *args, "--seed", "200000", "--no-plots", "--json")
    assert result.code == 0, result.stderr
    sweep = json.loads(result.stdout)
    assert (sweep["env"], sweep["metric"], sweep["episodes"], sweep["seed0"]) == (
        "pusht",
        "final_coverage",
        2,
        200000,
    )
    rows = sweep["checkpoints"]
    assert sorted(str(r["checkpoint"]) for r in rows) == ["20", "best"]
    assert {r["checkpoint"]: r["step"] for r in rows} == {20: 20, "best": 10}
    values = [r["final_coverage"] for r in rows]
    assert values == sorted(values, reverse=True)  # ranked, highest first
    assert (sweep["best_checkpoint"], sweep["final_coverage"]) == (
        rows[0]["checkpoint"],
        rows[0]["final_coverage"],
    )
    for row in rows:
        # Each checkpoint's evaluation is written as `--checkpoint STEP` writes it.
        folder = Path(row["eval"])
        assert folder.parent == tiny_run / "eval"
        assert folder.name.startswith(f"pusht-step{row['checkpoint']}-seed200000-n2-")
        metrics = json.loads((folder / "metrics.json").read_text())
        assert metrics["final_coverage"]["mean"] == row["final_coverage"]
        assert row["ci95"] == [
            metrics["final_coverage"]["ci95_low"],
            metrics["final_coverage"]["ci95_high"],
        ]
        assert metrics["success_rate"]["mean"] == row["success_rate"]
        assert (folder / "report.md").exists() and metrics["latency_ms_p50"] > 0
        assert [e["seed"] for e in metrics["per_episode"]] == [200000, 200001]
    # The same numbers as evaluating one checkpoint on its own.
    one = ["--run", tiny_run, "--checkpoint", "20", "--episodes", "2", "--seed", "200000"]
    alone = cli("eval", *one, "--no-plots", "--json")
    assert alone.code == 0, alone.stderr
    by_checkpoint = {r["checkpoint"]: r for r in rows}
    assert json.loads(alone.stdout)["final_coverage"]["mean"] == by_checkpoint[20]["final_coverage"]
    # A checkpoint knows its run's training data, and is compared with it.
    assert "training data" not in alone.stderr
    assert json.loads(alone.stdout)["data"] is not None
    # The table form names the ranking and the best.
    table = cli("eval", *args, "--seed", "200000", "--no-plots")
    assert table.code == 0, table.stderr
    assert "checkpoints ranked by final_coverage" in table.stdout
    assert f"best: checkpoint {sweep['best_checkpoint']}" in table.stdout


def test_eval_checkpoint_all_since_keeps_the_later_checkpoints(cli, tiny_run: Path) -> None:
    args = ["--run", tiny_run, "--checkpoint", "all", "--env", "pusht", "--episodes", "1"]
    result = cli("eval", *args, "--since", "15", "--no-plots", "--json")
    assert result.code == 0, result.stderr
    assert [r["checkpoint"] for r in json.loads(result.stdout)["checkpoints"]] == [20]
    # Past the last checkpoint: one line, nothing evaluated.
    none = cli("eval", *args, "--since", "21", "--no-plots")
    assert none.code != 0
    (line,) = none.stderr.strip().splitlines()
    assert "keeps no policy checkpoint from step 21 on" in line
    # --since belongs to the sweep.
    alone = cli("eval", "--run", tiny_run, "--checkpoint", "20", "--since", "10")
    assert alone.code == 2 and "--since takes --checkpoint all" in alone.stderr


def test_eval_checkpoint_all_needs_a_run(cli, in_tmp: Path) -> None:
    result = cli("eval", "--policy", "zoo:pusht", "--checkpoint", "all", "--episodes", "1")
    assert result.code == 2
    (line,) = result.stderr.strip().splitlines()
    assert "--checkpoint all takes the checkpoints of a --run" in line
    assert not (in_tmp / "eval").exists()
