"""Goal-conditioned runs through the command line: trained and recorded, and refused in one
line by the commands that cannot command goals yet."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_queue) -> Path:
    monkeypatch.chdir(tmp_path)
    run_queue(1)  # an idle machine: no note on busy cores before the one-line errors
    return tmp_path


@pytest.fixture
def goal_run(cli, in_tmp: Path, tiny_data: Path, tiny_config: Path) -> Path:
    args = ["--data", tiny_data, "--run", "runs/goal", "--config", tiny_config]
    result = cli("train", *args, "--device", "cpu", "--goal-window", "2")
    assert result.code == 0, result.stderr
    return Path("runs/goal")


def test_train_goal_window_records_the_goal_spec(goal_run: Path) -> None:
    manifest = json.loads((goal_run / "policy" / "manifest.json").read_text())
    assert manifest["goal"] == {"window": 2, "source": "final"}
    assert "goal:\n  window: 2\n  source: final\n" in (goal_run / "config.yaml").read_text()


def test_a_checkpoint_of_a_goal_run_knows_how_its_goals_were_taken(goal_run: Path) -> None:
    from vqbet_cli.artifacts.loader import load_policy

    (latest, *_) = sorted((goal_run / "policy" / "checkpoints").glob("step_*"), reverse=True)
    policy = load_policy(goal_run, checkpoint=int(latest.name.removeprefix("step_")))
    assert policy.info["goal"] == {"window": 2, "source": "final"}
    assert policy.goal_source == "final" and policy.goal_window == 2


@pytest.mark.parametrize(
    "command, says",
    [
        (["eval", "--episodes", "1", "--no-plots"], "command its goals (vqbet eval --goals"),
        (["rollout", "--episodes", "1", "--out", "rolled.zarr"], "command its goals"),
        (["deploy", "--robot", "sim:pusht", "--episodes", "1"], "command its goals"),
        (["deploy", "--robot", "stretch", "--episodes", "1"], "not available yet"),
    ],
)
def test_commands_without_goals_refuse_a_goal_conditioned_policy(
    cli, goal_run: Path, command: list[str], says: str
) -> None:
    source = ["--run", goal_run] if command[0] != "deploy" else ["--policy", goal_run]
    result = cli(*command, *source)
    assert result.code != 0
    (line,) = result.stderr.strip().splitlines()
    assert "goal-conditioned (a goal of 2 observations)" in line and says in line
    assert not (goal_run / "eval").exists() and not Path("rolled.zarr").exists()


def _refused_goal_training(cli, tiny_data: Path, tiny_config: Path, *options: str) -> str:
    """The one line a goal-conditioned training with `options` is refused with, after
    checking that it wrote nothing."""
    args = ["--data", tiny_data, "--run", "runs/g", "--config", tiny_config, "--device", "cpu"]
    result = cli("train", *args, "--goal-window", "2", *options)
    assert result.code != 0
    (line,) = result.stderr.strip().splitlines()
    assert not Path("runs/g/tokenizer").exists() and not Path("runs/g/policy").exists()
    return line


def test_eval_every_with_goals_the_data_cannot_give_is_refused_before_anything_is_written(
    cli, in_tmp: Path, tiny_data: Path, tiny_config: Path
) -> None:
    line = _refused_goal_training(cli, tiny_data, tiny_config, "--eval-every", "10")
    assert "no key state to draw pusht goals from" in line  # the store has no PushT states


def test_a_bad_goal_source_is_refused_in_one_line(
    cli, in_tmp: Path, tiny_data: Path, tiny_config: Path
) -> None:
    args = ["--data", tiny_data, "--run", "runs/g", "--config", tiny_config]
    result = cli("train", *args, "--goal-window", "2", "--goal-source", "past")
    assert result.code == 2
    (line,) = result.stderr.strip().splitlines()
    assert "GoalConfig.source must be one of final, future" in line


def test_subgoal_goals_on_data_without_named_sub_goals_are_refused_before_training(
    cli, in_tmp: Path, tiny_data: Path, tiny_config: Path
) -> None:
    line = _refused_goal_training(cli, tiny_data, tiny_config, "--goal-source", "subgoal")
    assert "goal source 'subgoal' needs data of an environment with named sub-goals" in line


def test_scene_goals_on_data_of_an_environment_without_scene_goals_are_refused(
    cli, in_tmp: Path, tiny_data: Path, tiny_config: Path
) -> None:
    line = _refused_goal_training(cli, tiny_data, tiny_config, "--goal-source", "scene")
    assert "goal source 'scene' needs data of an environment that builds its goals" in line


@pytest.fixture
def pusht_goal_run(
    cli, in_tmp: Path, pusht_subset: Path, tiny_config: Path, monkeypatch: pytest.MonkeyPatch
) -> Path:
    """A goal-conditioned run on 6 real PushT demos (their states give the goal poses),
    evaluated in a PushT whose episodes are cut short."""
    import yaml

    from tests.train.test_eval_every import use_short_pusht

    imported = cli(
        "data", "import", pusht_subset, "--format", "diffusion-policy", "--out", "p.zarr"
    )
    assert imported.code == 0, imported.stderr
    config = yaml.safe_load(tiny_config.read_text())
    config["train"]["holdout_fraction"] = 0.34  # 2 of the 6 episodes held out: the goals'
    Path("goal.yaml").write_text(yaml.safe_dump(config))
    args = ["--data", "p.zarr", "--run", "runs/pg", "--config", "goal.yaml", "--device", "cpu"]
    result = cli("train", *args, "--goal-window", "2", "--seed", "1")
    assert result.code == 0, result.stderr
    use_short_pusht(monkeypatch)
    return Path("runs/pg")


def test_eval_commands_random_goals_and_a_goals_file_repeats_them(
    cli, pusht_goal_run: Path
) -> None:
    from vqbet_cli.cli.runopts import resolve_run
    from vqbet_cli.data.demonstrations import split_episodes

    args = ["--run", pusht_goal_run, "--episodes", "3", "--no-plots", "--json"]
    drawn = cli("eval", *args, "--goals", "random")
    assert drawn.code == 0, drawn.stderr
    metrics = json.loads(drawn.stdout)
    _, held = split_episodes(6, 0.34, 1)  # the run's held-out split (train.seed 1)
    assert len(held) == 2
    assert metrics["goals"] == {
        "from": f"random: final observations of {len(held)} held-out episodes of p.zarr",
        "count": 3,
    }
    (folder,) = (resolve_run(pusht_goal_run) / "eval").iterdir()
    written = json.loads((folder / "goals.json").read_text())
    assert [g["seed"] for g in written["goals"]] == [100000, 100001, 100002]
    assert {g["source"]["episode"] for g in written["goals"]} <= set(held.tolist())
    assert all(len(g["observations"]) == 2 for g in written["goals"])
    # The same goals from the file: the same episodes, step for step.
    again = cli("eval", *args, "--goals", folder / "goals.json")
    assert again.code == 0, again.stderr
    # The training data named with --goal-data (a zoo model's way) still gives held-out goals.
    named = cli("eval", *args, "--goals", "random", "--goal-data", "p.zarr")
    assert named.code == 0, named.stderr
    assert json.loads(named.stdout)["goals"] == metrics["goals"]
    # vqbet rollout commands the same goals: the same episodes, stored.
    rolled = cli(
        "rollout",
        "--run",
        pusht_goal_run,
        "--episodes",
        "3",
        "--out",
        "r.zarr",
        "--goals",
        folder / "goals.json",
    )
    assert rolled.code == 0, rolled.stderr
    from vqbet_cli.data.store import EpisodeStore

    steps = [e["steps"] for e in json.loads((folder / "metrics.json").read_text())["per_episode"]]
    stored = EpisodeStore.open("r.zarr")
    assert stored.lengths.tolist() == steps
    # The store keeps what each episode was commanded.
    commands = [{"seed": g["seed"], "command": g["command"]} for g in written["goals"]]
    assert stored.attrs["source"]["goals"] == commands
    repeated = json.loads(again.stdout)
    for key in ("final_coverage", "max_coverage", "success_rate"):
        assert repeated[key] == metrics[key]
    assert repeated["goals"]["from"] == str(folder / "goals.json")


def test_eval_every_commands_goals_and_keeps_the_best_by_their_score(
    cli, pusht_goal_run: Path
) -> None:
    # The run's policy stage again, evaluated every 10 steps against commanded goals.
    args = ["--run", pusht_goal_run, "--device", "cpu", "--eval-every", "10"]
    result = cli("train", "--stage", "gpt", *args, "--eval-episodes", "2", "--force")
    assert result.code == 0, result.stderr
    records = [json.loads(line) for line in (pusht_goal_run / "policy" / "evals.jsonl").open()]
    assert [r["step"] for r in records] == [10, 20]
    assert all(r["metric"] == "final_coverage" for r in records)  # against the commanded goals
    assert (pusht_goal_run / "policy" / "best").is_dir()


def test_deploy_on_the_simulated_robot_commands_the_goals_eval_commands(
    cli, pusht_goal_run: Path
) -> None:
    """The same goals and seeds: deploying in simulation takes eval's actions, so it ends
    with eval's coverage of each commanded goal."""
    evaluated = cli(
        "eval", "--run", pusht_goal_run, "--episodes", "2", "--goals", "random", "--no-plots"
    )
    assert evaluated.code == 0, evaluated.stderr
    from vqbet_cli.cli.runopts import resolve_run

    (folder,) = (resolve_run(pusht_goal_run) / "eval").iterdir()
    goals = folder / "goals.json"
    metrics = json.loads((folder / "metrics.json").read_text())
    args = ["--robot", "sim:pusht", "--policy", pusht_goal_run, "--episodes", "2", "--json"]
    deployed = cli("deploy", *args, "--goals", goals, "--hz", "200", "--watchdog", "5")
    assert deployed.code == 0, deployed.stderr
    report = json.loads(deployed.stdout)
    evaluated_coverage = [e["coverage"] for e in metrics["per_episode"]]
    deployed_coverage = [e["coverage"] for e in report["per_episode"]]
    assert deployed_coverage == pytest.approx(evaluated_coverage)


def test_a_goal_conditioned_zoo_folder_is_commanded_its_held_out_goals(
    cli, pusht_goal_run: Path
) -> None:
    exported = cli("zoo", "add", pusht_goal_run, "--out", "zoo-goal", "--name", "goal")
    assert exported.code == 0, exported.stderr
    args = ["--policy", "zoo-goal", "--episodes", "2", "--no-plots", "--json", "--goals", "random"]
    from_run = cli("eval", "--run", pusht_goal_run, *args[2:])
    from_zoo = cli("eval", *args, "--goal-data", "p.zarr")
    assert from_run.code == 0 and from_zoo.code == 0, from_zoo.stderr
    # The same held-out episodes, the same goals, the same episodes.
    assert json.loads(from_zoo.stdout)["goals"] == json.loads(from_run.stdout)["goals"]
    assert (
        json.loads(from_zoo.stdout)["final_coverage"]
        == json.loads(from_run.stdout)["final_coverage"]
    )


def test_goals_for_a_policy_that_takes_none_are_refused(cli, in_tmp: Path, tiny_data, tiny_config):
    args = ["--data", tiny_data, "--run", "runs/plain", "--config", tiny_config, "--device", "cpu"]
    assert cli("train", *args).code == 0
    result = cli("eval", "--run", "runs/plain", "--episodes", "1", "--goals", "random")
    assert result.code == 2
    (line,) = result.stderr.strip().splitlines()
    assert "not goal-conditioned: it takes no goals" in line
    assert not Path("runs/plain/eval").exists()
    stray = cli("eval", "--run", "runs/plain", "--goal-data", tiny_data)
    assert stray.code == 2 and "--goal-data takes --goals random" in stray.stderr


def test_blockpush_goals_are_built_from_each_episodes_scene(
    cli, in_tmp: Path, tiny_config: Path
) -> None:
    import yaml

    collected = cli("data", "collect", "--env", "blockpush", "--episodes", "3", "--out", "b.zarr")
    assert collected.code == 0, collected.stderr
    config = yaml.safe_load(tiny_config.read_text())
    config["tokenizer"]["chunk"] = 1
    Path("bp.yaml").write_text(yaml.safe_dump(config))
    args = ["--data", "b.zarr", "--run", "runs/bp", "--config", "bp.yaml", "--device", "cpu"]
    assert cli("train", *args, "--goal-window", "2").code == 0
    run = ["--run", "runs/bp", "--episodes", "2", "--no-plots", "--json"]
    drawn = cli("eval", *run, "--goals", "random")
    assert drawn.code == 0, drawn.stderr
    metrics = json.loads(drawn.stdout)
    assert 0.0 <= metrics["goal_success_rate"]["mean"] <= 1.0
    (folder,) = Path("runs/bp/eval").iterdir()
    written = json.loads((folder / "goals.json").read_text())["goals"]
    # Commands only: the goal observations are each episode's own scene, built at reset.
    assert all(
        "observations" not in g and g["command"]["assignment"] in ([0, 1], [1, 0]) for g in written
    )
    again = cli("eval", *run, "--goals", folder / "goals.json")
    assert again.code == 0, again.stderr
    assert json.loads(again.stdout)["goal_success_rate"] == metrics["goal_success_rate"]
    # Trained on the goals evaluation builds: each demo's scene and fulfilled command.
    scene = ["--run", "runs/bp-scene", "--goal-window", "2", "--goal-source", "scene"]
    assert cli("train", *args[:2], *args[4:], *scene).code == 0
    manifest = json.loads(Path("runs/bp-scene/policy/manifest.json").read_text())
    assert manifest["goal"] == {"window": 2, "source": "scene"}
    assert cli("eval", "--run", "runs/bp-scene", *run[2:], "--goals", "random").code == 0


def test_ablate_compares_conditional_methods_on_the_same_goals(
    cli, in_tmp: Path, tiny_config: Path
) -> None:
    import yaml

    from vqbet_cli.collect.episodes import collect_episodes

    collect_episodes("blockpush", in_tmp / "b.zarr", 4, seed=0)
    config = yaml.safe_load(tiny_config.read_text())
    config["tokenizer"]["chunk"] = 1
    config["train"].update(steps=12, checkpoint_every=6, log_every=6)
    config["beso"] = {"obs_window": 3, "chunk": 2, "hidden": 16, "n_layer": 1, "n_head": 2}
    Path("bp.yaml").write_text(yaml.safe_dump(config))
    args = ["--data", "b.zarr", "--run", "runs/bp", "--config", "bp.yaml", "--device", "cpu"]
    assert cli("train", *args, "--goal-window", "2").code == 0
    study = ["--run", "runs/bp", "--methods", "bc,cfg-beso", "--seeds", "1", "--episodes", "2"]
    result = cli("ablate", *study, "--device", "cpu", "--json")
    assert result.code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert list(summary["variants"]) == ["base", "bc", "cfg-beso"]
    assert "rank_by_goal_success_rate" in summary  # ranked by the goal score
    (folder,) = Path("runs/bp/comparisons").iterdir()
    arms = json.loads((folder / "results.json").read_text())["arms"]
    assert all("goal_success_rate" in arm["summary"] for arm in arms)
