"""`vqbet ablate --launcher ray`: arms in waves of independent tasks, the same table."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest


def test_waves_put_each_arm_after_the_arms_it_needs(base_run: Path) -> None:
    from vqbet_cli.ablate.study import Study, arm_waves
    from vqbet_cli.ablate.variants import variants_from_options
    from vqbet_cli.artifacts.runs import load_run_config

    cfg = load_run_config(base_run)
    variants = variants_from_options(cfg, no_residual=True, beta=1.0, mask_dead_codes=True)
    study = Study(
        base=base_run,
        base_cfg=cfg,
        folder=base_run / "ablations" / "w",
        variants=variants,
        seeds=[0, 1],
        steps=cfg.train.steps,
        episodes=1,
        eval_seed=100000,
    )
    arms = study.arms()
    waves = arm_waves(study, list(range(len(arms))))
    named = [{f"{arms[i][0].name}-s{arms[i][1]}" for i in wave} for wave in waves]
    # Seed 0's base tokenizer is the base run's: beta-1 reuses it at once. Seed 1's is
    # trained by its base arm first; masking evaluates the base arms' policies.
    assert named == [
        {"base-s0", "no-residual-s0", "beta-1-s0", "base-s1", "no-residual-s1"},
        {"beta-1-s1"},
        {"mask-dead-codes-s0", "mask-dead-codes-s1"},
    ]


def test_ray_launcher_writes_the_table_the_local_launcher_writes(cli, base_run: Path) -> None:
    pytest.importorskip("ray")
    common = ["ablate", "--run", base_run, "--methods", "bc", "--seeds", "1"]
    common += ["--episodes", "2", "--threads", "1", "--device", "cpu", "--json"]
    local = cli(*common, "--name", "local")
    assert local.code == 0, local.stderr
    remote = cli(*common, "--name", "ray", "--launcher", "ray")
    assert remote.code == 0, remote.stderr
    assert "bc, seed 0: sent to Ray" in remote.stderr
    assert json.loads(remote.stdout) == json.loads(local.stdout)
    folder = base_run / "comparisons"
    tables = [(folder / name / "table.md").read_text() for name in ("local", "ray")]
    assert tables[0] == tables[1]
    arm = json.loads((folder / "ray" / "arms" / "bc-s0" / "result.json").read_text())
    assert arm["trained_here"] and Path(arm["source"]).name == "bc-s0"


def test_without_ray_the_ray_launcher_is_refused_in_one_line(
    cli, base_run: Path, monkeypatch: pytest.MonkeyPatch, run_queue
) -> None:
    run_queue(1)
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    args = ["ablate", "--run", base_run, "--methods", "bc", "--seeds", "1", "--launcher", "ray"]
    result = cli(*args)
    assert result.code != 0
    assert result.stderr.strip().splitlines() == [
        "error: --launcher ray needs Ray: pip install 'vqbet-cli[ray]' (or 'ray>=2.9')"
    ]
    wrong = cli("ablate", "--run", base_run, "--methods", "bc", "--launcher", "slurm")
    assert wrong.code != 0 and "--launcher must be local or ray" in wrong.stderr
