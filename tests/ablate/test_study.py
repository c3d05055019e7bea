"""Studies: arms of other methods, arms run in parts, and runs adopted as arms."""

from __future__ import annotations

from pathlib import Path

import pytest


def _study(base_run: Path, methods: list[str], name: str):
    from vqbet_cli.ablate.study import Study, prepare
    from vqbet_cli.ablate.variants import method_variants
    from vqbet_cli.artifacts.runs import load_run_config

    cfg = load_run_config(base_run)
    study = Study(
        base=base_run,
        base_cfg=cfg,
        folder=base_run / "comparisons" / name,
        variants=method_variants(cfg, methods),
        seeds=[0],
        steps=cfg.train.steps,
        episodes=1,
        eval_seed=100000,
    )
    prepare(study, force=False)
    return study


def test_other_methods_train_as_arms_without_a_tokenizer(base_run: Path) -> None:
    from vqbet_cli.ablate.study import run_study
    from vqbet_cli.artifacts.runs import load_run_config

    study = _study(base_run, ["bc", "bet"], "x")
    arms = {a["variant"]: a for a in run_study(study)}
    assert set(arms) == {"base", "bc", "bet"}
    assert not arms["base"]["trained_here"] and arms["bc"]["trained_here"]
    assert not (study.arm_dir(study.variants[1], 0) / "tokenizer").exists()
    assert load_run_config(study.arm_dir(study.variants[2], 0)).method == "bet"
    assert set(arms["bc"]["metrics"]) == {"p2", "p1", "mode_entropy_bits"}


def test_an_arm_of_another_method_keeps_only_the_bases_sampling_seed(
    base_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import vqbet_cli.artifacts.loader as policy_module
    from vqbet_cli.ablate.study import run_study

    # The base recommends VQ-BeT-specific sampling; only its seed applies to a BC arm.
    (base_run / "sampling.yaml").write_text("temperature: 0.5\nchunk_mode: receding\nseed: 7\n")
    seen = {}
    real_load = policy_module.load_policy

    def recording_load(path, device="cpu", sampling=None, checkpoint=None, **inference):
        policy = real_load(
            path, device=device, sampling=sampling, checkpoint=checkpoint, **inference
        )
        seen[Path(path).name] = policy.sampling
        return policy

    monkeypatch.setattr(policy_module, "load_policy", recording_load)
    run_study(_study(base_run, ["bc"], "y"))
    base, bc = seen["base"], seen["bc-s0"]
    assert (base.temperature, base.chunk_mode, base.seed) == (0.5, "receding", 7)
    assert (bc.temperature, bc.chunk_mode, bc.seed) == (1.0, "average", 7)


def test_only_runs_the_named_arms_and_a_second_pass_completes_the_study(base_run: Path) -> None:
    from vqbet_cli.ablate.study import run_study

    study = _study(base_run, ["bc", "bet"], "parts")
    first = run_study(study, only={"bc"})
    assert [a["variant"] for a in first] == ["bc"]
    assert not study.arm_dir(study.variants[2], 0).exists()  # bet not started
    bc_result = (study.arm_dir(study.variants[1], 0) / "result.json").read_text()
    second = run_study(study)
    assert [a["variant"] for a in second] == ["base", "bc", "bet"]
    assert (study.arm_dir(study.variants[1], 0) / "result.json").read_text() == bc_result


def test_a_result_copied_from_another_study_or_damaged_is_refused(base_run: Path) -> None:
    import dataclasses
    import shutil

    from vqbet_cli.ablate.study import prepare, run_study
    from vqbet_cli.errors import UsageError

    study = _study(base_run, ["bc"], "one-episode")
    run_study(study)
    longer = dataclasses.replace(study, folder=base_run / "comparisons" / "two", episodes=2)
    prepare(longer, force=False)
    shutil.copytree(study.folder / "arms", longer.folder / "arms")
    with pytest.raises(
        UsageError,
        match=r"base-s0/result.json: the result of another study "
        r"\(base, seed 0, 12 steps, 1 episode from seed 100000; this study: "
        r"base, seed 0, 12 steps, 2 episodes",
    ):
        run_study(longer)
    (study.arm_dir(study.variants[1], 0) / "result.json").write_text("{not json")
    with pytest.raises(UsageError, match=r"bc-s0/result.json: not an arm's result"):
        run_study(study)


def _train_bc(cli, run: str, *extra: str) -> Path:
    args = ["train", "--method", "bc", "--data", "demos.zarr", "--run", run]
    result = cli(*args, "--config", "tiny.yaml", "--device", "cpu", *extra)
    assert result.code == 0, result.stderr
    return Path(run)


def test_a_run_trained_as_the_arm_would_be_is_adopted_instead_of_trained(
    cli, base_run: Path
) -> None:
    from vqbet_cli.ablate.adopt import adopt_runs
    from vqbet_cli.ablate.study import run_study

    elsewhere = _train_bc(cli, "runs/bc-elsewhere")
    study = _study(base_run, ["bc", "bet"], "adopt")
    study.adopted = adopt_runs(study, [elsewhere])
    assert study.adopted == {"bc-s0": elsewhere}
    arms = {a["variant"]: a for a in run_study(study, only={"bc"})}
    assert arms["bc"]["source"] == str(elsewhere) and arms["bc"]["adopted"]
    assert not arms["bc"]["trained_here"]
    assert not (study.arm_dir(study.variants[1], 0) / "policy").exists()  # nothing retrained
    # The adopted run's evaluation is the one the study would have made of its own arm.
    trained = run_study(_study(base_run, ["bc"], "trained"))
    assert trained[1]["metrics"] == arms["bc"]["metrics"]
    assert trained[1]["summary"] == arms["bc"]["summary"]


def test_runs_trained_unlike_every_arm_are_refused_with_the_difference(cli, base_run: Path) -> None:
    from vqbet_cli.ablate.adopt import adopt_runs
    from vqbet_cli.errors import UsageError

    study = _study(base_run, ["bc"], "refuse")
    longer = _train_bc(cli, "runs/bc-longer", "--steps", "14")
    with pytest.raises(UsageError, match=r"nearest is bc-s0: train\.steps \(14, the arm's 12\)"):
        adopt_runs(study, [longer])
    with pytest.raises(UsageError, match="no trained policy"):
        adopt_runs(study, [Path("runs/nothing")])
    same = _train_bc(cli, "runs/bc-a")
    with pytest.raises(UsageError, match="a bc run; this study trains bet, vqbet"):
        adopt_runs(_study(base_run, ["bet"], "bet-only"), [same])
    with pytest.raises(UsageError, match="both stand in for bc-s0"):
        adopt_runs(study, [same, _train_bc(cli, "runs/bc-b")])


def test_the_training_view_ignores_bookkeeping_and_other_methods_sections() -> None:
    import dataclasses

    from vqbet_cli.ablate.adopt import training_view
    from vqbet_cli.config import RunConfig

    cfg = dataclasses.replace(RunConfig(), method="bc")
    view = training_view(cfg)
    assert "policy" not in view and "tokenizer" not in view and "bc" in view
    quieter = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, log_every=7))
    assert training_view(quieter) == view
    other_bet = dataclasses.replace(cfg, bet=dataclasses.replace(cfg.bet, bins=3))
    assert training_view(other_bet) == view
    for change in ({"seed": 1}, {"steps": 10}, {"lr": 1e-3}):
        changed = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **change))
        assert training_view(changed) != view
    assert "tokenizer" in training_view(RunConfig())  # VQ-BeT's tokenizer is trained too
