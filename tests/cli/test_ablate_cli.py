"""`vqbet ablate`: variants trained with the same budget, evaluated alike, tabulated."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_ablate_trains_each_variant_and_writes_its_table(cli, base_run: Path) -> None:
    args = ["ablate", "--no-residual", "--beta", "1", "--mask-dead-codes", "--seeds", "2"]
    args += ["--episodes", "2", "--device", "cpu", "--json"]
    result = cli(*args)  # the newest run is the base
    assert result.code == 0, result.stderr
    (folder,) = (base_run / "ablations").iterdir()
    assert {"plan.json", "results.json", "table.md", "bars.png"} <= {
        p.name for p in folder.iterdir()
    }
    results = json.loads((folder / "results.json").read_text())
    arms = {(a["variant"], a["seed"]): a for a in results["arms"]}
    assert set(arms) == {
        (v, s) for v in ("base", "no-residual", "beta-1", "mask-dead-codes") for s in (0, 1)
    }
    # Seed 0's base arm is the base run itself (same seed and budget); seed 1's is trained.
    assert arms[("base", 0)]["source"] == str(base_run) and not arms[("base", 0)]["trained_here"]
    assert arms[("base", 1)]["trained_here"]
    # Masking evaluates the base arm's policy; it trains nothing.
    assert arms[("mask-dead-codes", 1)]["source"] == arms[("base", 1)]["source"]
    from vqbet_cli.artifacts.runs import load_run_config

    assert load_run_config(folder / "arms" / "no-residual-s1").tokenizer.layers == 1
    assert load_run_config(folder / "arms" / "beta-1-s1").policy.beta == 1.0
    assert load_run_config(folder / "arms" / "beta-1-s1").train.steps == 12
    summary = json.loads(result.stdout)
    assert summary["metrics"] == ["p2", "p1", "mode_entropy_bits"]
    beta = summary["variants"]["beta-1"]["p1"]
    base = summary["variants"]["base"]["p1"]
    per_seed = [beta["per_seed"][s] - base["per_seed"][s] for s in ("0", "1")]
    assert beta["delta"]["mean"] == pytest.approx(sum(per_seed) / 2)
    table = (folder / "table.md").read_text()
    assert "single-layer VQ" in table and "beta = 1" in table and "dead codes masked" in table

    # The same command again finds every arm done and trains nothing.
    stamps = {p: p.stat().st_mtime_ns for p in folder.glob("arms/*/result.json")}
    again = cli(*args)
    assert again.code == 0, again.stderr
    assert "training" not in again.stderr
    assert stamps == {p: p.stat().st_mtime_ns for p in folder.glob("arms/*/result.json")}


def test_ablate_refuses_bad_requests_in_one_line(cli, base_run: Path, run_queue) -> None:
    run_queue(1)  # no note on busy cores before the one-line errors
    for args, message in (
        ([], "name at least one variant"),
        (["--beta", "0.1"], "already has beta 0.1"),
        (["--data-fraction", "1.5"], "--data-fraction"),
        (["--run", "nowhere", "--beta", "1"], "not a run directory"),
    ):
        result = cli("ablate", *(args if "--run" in args else ["--run", base_run, *args]))
        assert result.code != 0
        assert message in result.stderr and "Traceback" not in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    ok = cli("ablate", "--beta", "1", "--seeds", "1", "--episodes", "1", "--name", "x")
    assert ok.code == 0, ok.stderr
    clash = cli("ablate", "--beta", "2", "--seeds", "1", "--episodes", "1", "--name", "x")
    assert clash.code != 0 and "--force" in clash.stderr
    assert (base_run / "ablations" / "x" / "arms" / "beta-1-s0" / "result.json").exists()


def test_only_splits_a_study_and_the_last_part_writes_the_table(cli, base_run: Path) -> None:
    args = ["ablate", "--beta", "1", "--seeds", "1", "--episodes", "1", "--name", "parts"]
    part = cli(*args, "--only", "beta-1", "--json")
    assert part.code == 0, part.stderr
    assert "1 of 2 arms have results" in part.stderr
    assert json.loads(part.stdout) == {"complete": False, "arms_with_results": 1}
    folder = base_run / "ablations" / "parts"
    assert (folder / "arms" / "beta-1-s0" / "result.json").exists()
    assert not (folder / "table.md").exists()
    unknown = cli(*args, "--only", "beta-2")
    assert unknown.code == 2 and "unknown arm beta-2; this study has base, beta-1" in unknown.stderr
    not_a_run = cli(*args, "--adopt", "runs/nothing")
    assert not_a_run.code == 2 and "runs/nothing: no trained policy to adopt" in not_a_run.stderr
    rest = cli(*args, "--only", "base")
    assert rest.code == 0, rest.stderr
    assert (folder / "table.md").exists()


def test_a_run_trained_elsewhere_finds_its_data_from_any_folder(
    cli, base_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The base recorded its data as "demos.zarr", relative to the folder it trained in.
    base = base_run.resolve()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    args = ["--run", base, "--beta", "1", "--seeds", "1", "--episodes", "1", "--name", "away"]
    result = cli("ablate", *args)
    assert result.code == 0, result.stderr
    from vqbet_cli.artifacts.runs import load_run_config

    arm = load_run_config(base / "ablations" / "away" / "arms" / "beta-1-s0")
    assert Path(arm.data).resolve() == (tmp_path / "demos.zarr").resolve()
    # Evaluations find it too, to compare outcomes with it.
    from vqbet_cli import load_policy

    assert Path(load_policy(base).info["data"]).resolve() == (tmp_path / "demos.zarr").resolve()


def test_methods_are_trained_alike_evaluated_alike_and_ranked(cli, base_run: Path) -> None:
    from vqbet_cli.artifacts.runs import load_run_config

    args = ["ablate", "--methods", "vqbet,bc", "--seeds", "1", "--episodes", "2"]
    args += ["--device", "cpu"]
    result = cli(*args, "--json")
    assert result.code == 0, result.stderr
    folder = base_run / "comparisons" / "bc_s1_n12_e2"  # the base's own method is the base
    assert {"plan.json", "results.json", "table.md", "bars.png"} <= {
        p.name for p in folder.iterdir()
    }
    summary = json.loads(result.stdout)
    assert list(summary["variants"]) == ["base", "bc"]
    order = summary["rank_by_p2"]
    assert sorted(order) == ["base", "bc"]
    means = [summary["variants"][name]["p2"]["mean"] for name in order]
    assert means == sorted(means, reverse=True)
    results = json.loads((folder / "results.json").read_text())
    assert results["summary"]["rank_by_p2"] == order
    arms = {a["variant"]: a for a in results["arms"]}
    assert arms["base"]["source"] == str(base_run) and not arms["base"]["trained_here"]
    arm = load_run_config(folder / "arms" / "bc-s0")
    assert (arm.method, arm.train.steps, arm.train.seed) == ("bc", 12, 0)
    assert arms["bc"]["trained_here"] and not (folder / "arms" / "bc-s0" / "tokenizer").exists()
    # The same episodes for every method.
    for name in ("base", "bc"):
        assert (arms[name]["summary"]["seed0"], arms[name]["summary"]["episodes"]) == (100000, 2)
    assert (folder / "table.md").read_text().startswith(f"# Methods compared with {base_run}")
    # The table form; the same command again trains nothing.
    again = cli(*args)
    assert again.code == 0, again.stderr
    assert "training" not in again.stderr
    assert f"ranked by p2: {', '.join(order)}" in again.stdout


def test_methods_refuse_variants_and_unknown_names_in_one_line(
    cli, base_run: Path, run_queue
) -> None:
    run_queue(1)  # no note on busy cores before the one-line errors
    for args, message in (
        (["--methods", "bc", "--beta", "1"], "--methods compares methods; --beta varies VQ-BeT"),
        (["--methods", "gpt5"], "unknown method 'gpt5'"),
        (["--methods", "vqbet"], "name at least one method besides the base's"),
        (["--methods", "bc,bc"], "names a method twice"),
    ):
        result = cli("ablate", "--run", base_run, *args)
        assert result.code == 2, result.stderr
        (line,) = result.stderr.strip().splitlines()
        assert message in line
    assert not (base_run / "comparisons").exists()
