from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.train.conftest import TINY_CONFIG, make_store


@pytest.fixture(autouse=True)
def _idle_machine(run_queue) -> None:
    """No note on busy cores: on a loaded machine it would come before the one-line errors."""
    run_queue(1)


@pytest.fixture
def tiny(tmp_path: Path) -> tuple[Path, Path]:
    config = tmp_path / "tiny.yaml"
    config.write_text(TINY_CONFIG)
    return make_store(tmp_path / "tiny.zarr"), config


def _one_line_error(result, code: int) -> None:
    assert result.code == code, result.stderr
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1
    assert "Traceback" not in result.stderr


def test_tokenize_train_eval_rollout_end_to_end(cli, tmp_path: Path, tiny) -> None:
    data, config = tiny
    run = tmp_path / "runs" / "e2e"
    import torch

    before = torch.get_num_threads()
    result = cli(
        "tokenize", "--data", data, "--run", run, "--config", config, "--device", "cpu",
        "--threads", "1",
    )  # fmt: skip
    threads_used = torch.get_num_threads()
    torch.set_num_threads(before)
    assert result.code == 0, result.stderr
    assert threads_used == 1
    assert "tokenizer holdout: L1" in result.stdout
    result = cli("train", "--stage", "gpt", "--run", run, "--device", "cpu")
    assert result.code == 0, result.stderr
    assert (run / "policy" / "weights.safetensors").exists()
    assert len((run / "policy" / "log.jsonl").read_text().splitlines()) == 4
    result = cli("eval", "--run", run, "--env", "pusht", "--episodes", "2", "--json")
    assert result.code == 0, result.stderr
    metrics = json.loads(result.stdout)
    assert (metrics["env"], metrics["episodes"], metrics["seed0"]) == ("pusht", 2, 100000)
    for key in ("final_coverage", "max_coverage", "success_rate"):
        assert 0.0 <= metrics[key]["mean"] <= 1.0
    assert metrics["latency_ms_p50"] > 0 and metrics["latency_ms_p99"] >= metrics["latency_ms_p50"]
    written = list((run / "eval").glob("*/metrics.json"))
    assert len(written) == 1
    assert json.loads(written[0].read_text())["final_coverage"] == metrics["final_coverage"]
    # The last checkpoint is the final policy; an earlier one is a different policy.
    last = cli(
        "eval", "--run", run, "--env", "pusht", "--checkpoint", "20", "--episodes", "2", "--json"
    )
    assert last.code == 0, last.stderr
    assert json.loads(last.stdout)["final_coverage"] == metrics["final_coverage"]
    missing = cli("eval", "--run", run, "--env", "pusht", "--checkpoint", "7", "--episodes", "1")
    _one_line_error(missing, 4)
    assert "no policy checkpoint at step 7" in missing.stderr
    result = cli(
        "rollout",
        "--run",
        run,
        "--env",
        "pusht",
        "--episodes",
        "1",
        "--out",
        tmp_path / "roll.zarr",
    )
    assert result.code == 0, result.stderr
    report = json.loads(cli("data", "inspect", tmp_path / "roll.zarr", "--json").stdout)
    assert report["episodes"] == 1 and report["keys"]["obs"]["shape"] == [20]
    assert set(report["keys"]) == {"obs", "action", "state", "reward"}


def test_existing_stage_artefacts_need_force(cli, tmp_path: Path, tiny) -> None:
    data, config = tiny
    run = tmp_path / "r"
    assert cli("tokenize", "--data", data, "--run", run, "--config", config).code == 0
    before = (run / "tokenizer" / "manifest.json").read_text()
    result = cli("tokenize", "--data", data, "--run", run, "--config", config)
    _one_line_error(result, 5)
    assert (run / "tokenizer" / "manifest.json").read_text() == before


def test_bad_inputs_to_train_and_eval(cli, tmp_path: Path, tiny) -> None:
    data, config = tiny
    run = tmp_path / "r"
    assert cli("tokenize", "--data", data, "--run", run, "--config", config).code == 0
    wide = make_store(tmp_path / "wide.zarr", action_dim=3, obs_dim=21)
    result = cli("train", "--stage", "gpt", "--run", run, "--data", wide)
    _one_line_error(result, 3)
    assert "actions have 3 dimensions" in result.stderr
    assert not (run / "policy").exists()
    empty_run = tmp_path / "empty"
    empty_run.mkdir()
    (empty_run / "config.yaml").write_text(f"data: {data}\n")
    result = cli("train", "--stage", "gpt", "--run", empty_run)
    _one_line_error(result, 4)
    assert "no tokenizer" in result.stderr
    assert (empty_run / "config.yaml").exists()  # a run that was there before is kept
    result = cli("eval", "--policy", "zoo:nonexistent", "--env", "pusht")
    _one_line_error(result, 2)
    assert "unknown zoo model 'nonexistent'" in result.stderr
    result = cli("eval", "--run", run, "--env", "pusht")
    _one_line_error(result, 4)
    assert "no trained policy" in result.stderr
    result = cli("train", "--stage", "gpt", "--run", tmp_path / "missing")
    _one_line_error(result, 2)


def test_a_run_that_fails_before_training_leaves_no_run_behind(
    cli, tmp_path: Path, tiny, monkeypatch: pytest.MonkeyPatch
) -> None:
    data, config = tiny
    monkeypatch.chdir(tmp_path)
    good = cli("train", "--stage", "all", "--data", data, "--run", "runs/good", "--config", config)
    assert good.code == 0, good.stderr
    (chunk,) = (p for p in (data / "data" / "action").iterdir() if not p.name.startswith("."))
    chunk.write_bytes(b"\xff" * 64)  # a damaged chunk: found when training reads the data
    for args in (("tokenize", "--run", "runs/fresh"), ("train", "--stage", "all")):
        result = cli(*args, "--data", data, "--config", config)
        assert result.code == 3 and "Traceback" not in result.stderr
        assert result.stderr.splitlines()[-1].startswith("error: data/action: cannot decode")
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["good"]
    # ... so the newest run is still the one that trained.
    result = cli("eval", "--env", "pusht", "--episodes", "1", "--json")
    assert "using the newest run: runs/good" in result.stderr


def test_a_config_refused_before_a_new_run_is_made_announces_no_run(
    cli, tmp_path: Path, tiny, monkeypatch: pytest.MonkeyPatch
) -> None:
    data, config = tiny
    monkeypatch.chdir(tmp_path)
    result = cli("tokenize", "--data", data, "--config", config, "--steps", "-5")
    _one_line_error(result, 2)  # the error alone: no "new run" line for a run never made
    assert "steps must be >= 1" in result.stderr
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("command", ["tokenize", "train", "quickstart"])
def test_zero_threads_are_refused_before_anything_is_made(
    cli, tmp_path: Path, tiny, monkeypatch: pytest.MonkeyPatch, command: str
) -> None:
    data, config = tiny
    monkeypatch.chdir(tmp_path)
    args = ("--out", "qs") if command == "quickstart" else ("--data", data, "--config", config)
    result = cli(command, *args, "--threads", "0")
    _one_line_error(result, 2)
    assert "--threads must be >= 1" in result.stderr
    assert not (tmp_path / "runs").exists() and not (tmp_path / "qs").exists()


def test_corrupt_weights_are_refused_on_the_command_line(cli, tmp_path: Path, tiny) -> None:
    data, config = tiny
    run = tmp_path / "r"
    assert (
        cli("train", "--stage", "all", "--data", data, "--run", run, "--config", config).code == 0
    )
    weights = run / "tokenizer" / "weights.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    result = cli("eval", "--run", run, "--env", "pusht", "--episodes", "1")
    _one_line_error(result, 4)
    assert "corrupt or modified" in result.stderr
    assert not (run / "eval").exists()


def test_newest_run_is_used_and_named(
    cli, tmp_path: Path, tiny, monkeypatch: pytest.MonkeyPatch
) -> None:
    data, config = tiny
    monkeypatch.chdir(tmp_path)
    assert (
        cli("train", "--stage", "all", "--data", data, "--run", "runs/a", "--config", config).code
        == 0
    )
    result = cli("eval", "--env", "pusht", "--episodes", "1", "--json")
    assert result.code == 0, result.stderr
    assert "using the newest run: runs/a" in result.stderr


def test_zoo_add_list_show_and_load(
    cli, tmp_path: Path, tiny, monkeypatch: pytest.MonkeyPatch
) -> None:
    import vqbet_cli.artifacts.zoo as policy_module

    data, config = tiny
    run = tmp_path / "r"
    assert (
        cli("train", "--stage", "all", "--data", data, "--run", run, "--config", config).code == 0
    )
    assert cli("eval", "--run", run, "--env", "pusht", "--episodes", "1").code == 0
    metrics = next((run / "eval").glob("*/metrics.json"))
    zoo = tmp_path / "zoo"
    result = cli(
        "zoo",
        "add",
        run,
        "--name",
        "tiny",
        "--out",
        zoo / "tiny",
        "--description",
        "a test model",
        "--command",
        "vqbet train ...",
        "--eval",
        metrics,
    )
    assert result.code == 0, result.stderr
    assert not (zoo / "tiny" / "policy" / "checkpoints").exists()
    monkeypatch.setattr(policy_module, "zoo_root", lambda: zoo)
    listing = json.loads(cli("zoo", "list", "--json").stdout)
    assert list(listing) == ["tiny"] and listing["tiny"]["env"] == "pusht"
    card = json.loads(cli("zoo", "show", "tiny", "--json").stdout)
    assert card["commands"] == ["vqbet train ..."] and card["eval"]["episodes"] == 1
    import vqbet_cli

    policy = vqbet_cli.load_policy("zoo:tiny")
    assert policy.act([256.0] * 20).shape == (2,)
    result = cli("zoo", "show", "huge")
    _one_line_error(result, 2)


def test_zoo_add_ships_a_chosen_checkpoint(cli, tmp_path: Path, tiny) -> None:
    import numpy as np

    import vqbet_cli

    data, config = tiny
    run = tmp_path / "r"
    assert (
        cli("train", "--stage", "all", "--data", data, "--run", run, "--config", config).code == 0
    )
    result = cli(
        "zoo", "add", run, "--name", "early", "--out", tmp_path / "early", "--checkpoint", 10
    )
    assert result.code == 0, result.stderr
    card = json.loads((tmp_path / "early" / "card.json").read_text())
    assert card["training"]["steps"] == 10 and card["training"]["of_steps"] == 20
    obs = np.full(20, 200.0, dtype=np.float32)
    early = vqbet_cli.load_policy(tmp_path / "early")
    at_ten = vqbet_cli.load_policy(run, checkpoint=10)
    last = vqbet_cli.load_policy(run)
    assert np.array_equal(early.act(obs), at_ten.act(obs))
    assert not np.array_equal(early.act(obs), last.act(obs))
    assert card["policy_hash"] != json.loads((run / "manifest.json").read_text())["policy_hash"]


def test_eval_every_keeps_the_best_policy_and_zoo_ships_it(
    cli, tmp_path: Path, tiny, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    import vqbet_cli
    from tests.train.test_eval_every import use_short_pusht

    use_short_pusht(monkeypatch)
    data, config = tiny
    run = tmp_path / "r"
    result = cli(
        "train",
        "--stage",
        "all",
        "--data",
        data,
        "--run",
        run,
        "--config",
        config,
        "--eval-every",
        8,
        "--eval-episodes",
        2,
        "--eval-seed",
        7,
    )
    assert result.code == 0, result.stderr
    records = [json.loads(line) for line in (run / "policy/evals.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [8, 16, 20]
    assert {(r["episodes"], r["seed0"]) for r in records} == {(2, 7)}
    assert result.stderr.count("eval step ") == 3
    evals = json.loads((run / "last_train.json").read_text())["policy"]["evals"]
    best = max(records, key=lambda r: r["value"])
    assert (evals["metric"], evals["best_step"]) == ("final_coverage", best["step"])
    assert f"best policy: step {best['step']}, final_coverage" in result.stdout
    result = cli(
        "zoo", "add", run, "--name", "best", "--out", tmp_path / "z", "--checkpoint", "best"
    )
    assert result.code == 0, result.stderr
    card = json.loads((tmp_path / "z" / "card.json").read_text())
    assert card["training"]["steps"] == best["step"] and card["training"]["of_steps"] == 20
    shipped, kept = (
        vqbet_cli.load_policy(tmp_path / "z"),
        vqbet_cli.load_policy(run, checkpoint="best"),
    )
    for key, value in kept.model.state_dict().items():
        assert torch.equal(shipped.model.state_dict()[key], value), key
    result = cli("zoo", "add", run, "--name", "x", "--out", tmp_path / "x", "--checkpoint", "good")
    _one_line_error(result, 2)
    assert "checkpoint must be a training step or 'best'" in result.stderr


def test_eval_every_refuses_an_unregistered_environment_up_front(cli, tmp_path: Path, tiny) -> None:
    import zarr

    _, config = tiny
    data = make_store(tmp_path / "elsewhere.zarr")
    zarr.open_group(str(data), mode="r+").attrs["env"] = "elsewhere"
    run = tmp_path / "r"
    args = ("--data", data, "--run", run, "--config", config, "--eval-every", 5)
    result = cli("train", "--stage", "all", *args)
    _one_line_error(result, 2)
    assert "environment 'elsewhere' is not registered" in result.stderr
    assert not (run / "tokenizer").exists() and not (run / "policy").exists()
    # Without --eval-every the same data trains.
    assert cli("tokenize", "--data", data, "--run", run, "--config", config).code == 0
    result = cli("train", "--stage", "gpt", "--run", run, "--eval-every", 5)
    _one_line_error(result, 2)
    assert not (run / "policy").exists()


BASELINE_CONFIG = """\
method: bet
bc: {obs_window: 3, chunk: 2, hidden: 32, layers: 2}
bet: {obs_window: 3, chunk: 2, bins: 4, n_layer: 1, n_head: 2, n_embd: 16, head_hidden: 16}
train: {steps: 20, batch_size: 16, warmup_steps: 2, checkpoint_every: 10, log_every: 5}
"""


def test_unknown_method_and_a_tokenizer_stage_without_tokenizer_are_usage_errors(
    cli, tmp_path: Path, tiny
) -> None:
    data, config = tiny
    run = tmp_path / "r"
    result = cli("train", "--method", "gail", "--data", data, "--run", run, "--config", config)
    _one_line_error(result, 2)
    known = "bc, bet, c-beso, cfg-beso, diffusion-c, diffusion-t, vqbet"
    assert f"unknown method 'gail' (known: {known})" in result.stderr
    result = cli("train", "--method", "bc", "--stage", "vq", "--data", data, "--run", run)
    _one_line_error(result, 2)
    assert "method bc has no tokenizer" in result.stderr
    assert not run.exists()


def test_the_help_names_every_method_of_the_registry(cli) -> None:
    from vqbet_cli.models.methods import method_names

    # The option table's borders go, so that a list wrapped over its lines reads as one.
    text = " ".join(cli("train", "--help").stdout.replace("│", " ").split())
    baselines = [name for name in method_names() if name != "vqbet"]
    assert f"--method {'|'.join(baselines)} trains a baseline" in text
    assert ", ".join(method_names()) in text


def test_a_recipe_chooses_the_baseline_and_the_method_option_overrides_it(
    cli, tmp_path: Path, tiny
) -> None:
    data, _ = tiny
    config = tmp_path / "baseline.yaml"
    config.write_text(BASELINE_CONFIG)
    run = tmp_path / "bet"
    result = cli("train", "--stage", "all", "--data", data, "--run", run, "--config", config)
    assert result.code == 0, result.stderr
    assert (run / "policy" / "config.yaml").read_text().startswith("method: bet\n")
    assert not (run / "tokenizer").exists()
    assert json.loads((run / "manifest.json").read_text())["method"] == "bet"
    run = tmp_path / "bc"
    args = ("--data", data, "--run", run, "--config", config, "--eval-every", 10)
    result = cli("train", "--method", "bc", *args, "--eval-episodes", 1)
    assert result.code == 0, result.stderr
    assert "best policy: step" in result.stdout
    assert (run / "policy" / "best" / "manifest.json").exists()
    assert len((run / "policy" / "evals.jsonl").read_text().splitlines()) == 2
    result = cli("eval", "--run", run, "--env", "pusht", "--checkpoint", "best", "--json")
    assert result.code == 0, result.stderr
    # Resuming from the last checkpoint rewrites the same final policy.
    before = (run / "policy" / "weights.safetensors").read_bytes()
    result = cli("train", "--method", "bc", "--run", run, "--resume", "--eval-episodes", 1)
    assert result.code == 0, result.stderr
    assert (run / "policy" / "weights.safetensors").read_bytes() == before


DIFFUSION_CONFIG = """\
diffusion: {obs_window: 2, chunk: 4, hidden: 32, n_layer: 1, n_head: 2, levels: 1, groups: 4,
  train_steps: 10, inference_steps: 3}
train: {steps: 8, batch_size: 16, warmup_steps: 2, checkpoint_every: 4, log_every: 4}
"""


@pytest.mark.parametrize(
    "method", [pytest.param("diffusion-c", marks=pytest.mark.slow), "diffusion-t"]
)
def test_diffusion_policies_train_load_and_act_through_the_cli(
    cli, tmp_path: Path, tiny, method: str
) -> None:
    import numpy as np

    from vqbet_cli.artifacts.loader import load_policy

    data, _ = tiny
    config = tmp_path / "diffusion.yaml"
    config.write_text(DIFFUSION_CONFIG)
    run = tmp_path / method
    result = cli("train", "--method", method, "--data", data, "--run", run, "--config", config)
    assert result.code == 0, result.stderr
    assert json.loads((run / "manifest.json").read_text())["method"] == method
    policy = load_policy(run)
    assert (policy.chunk, policy.obs_window) == (4, 2)
    action = policy.act(np.full(20, 256.0, np.float32))
    # Actions come back in the data's units (pixels around 256), not normalised ones.
    assert action.shape == (2,) and np.isfinite(action).all() and np.abs(action).max() > 50
    result = cli("eval", "--run", run, "--env", "pusht", "--episodes", 1, "--no-plots", "--json")
    assert result.code == 0, result.stderr
    assert json.loads(result.stdout)["episodes"] == 1


def test_a_run_resumes_from_another_folder(
    cli, tmp_path: Path, tiny, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Trained with a relative data path, then resumed from a folder where it does not resolve.
    data, config = tiny
    monkeypatch.chdir(tmp_path)
    args = ["--run", "runs/r", "--config", config, "--device", "cpu"]
    result = cli("train", "--stage", "all", "--data", data.name, *args)
    assert result.code == 0, result.stderr
    run = (tmp_path / "runs" / "r").resolve()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    resumed = cli("train", "--stage", "gpt", "--run", run, "--device", "cpu", "--resume")
    assert resumed.code == 0, resumed.stderr
    assert "policy:" in resumed.stdout


def test_training_warns_when_episodes_share_one_start_and_offsets_use_sampled_codes(
    cli, tmp_path: Path
) -> None:
    import numpy as np

    from vqbet_cli.data.store import EpisodeStore

    rng = np.random.default_rng(0)
    data = tmp_path / "one-start.zarr"
    with EpisodeStore.create(
        data, env="pusht", fps=10, obs_keys=["obs"], action_keys=["action"]
    ) as store:
        for _ in range(6):
            steps = np.vstack([np.zeros((1, 2)), rng.normal(0, 5, (24, 2))])
            actions = (256 + np.cumsum(steps, axis=0)).astype(np.float32)
            store.append_episode({"obs": np.tile(actions, 10), "action": actions})
    config = tmp_path / "tiny.yaml"
    config.write_text(TINY_CONFIG)
    result = cli("train", "--data", data, "--run", tmp_path / "a", "--config", config)
    assert result.code == 0, result.stderr
    assert "warning: the episodes start from one state" in result.stderr
    config.write_text(TINY_CONFIG.replace("policy:\n", 'policy:\n  offset_codes: "true"\n'))
    result = cli("train", "--data", data, "--run", tmp_path / "b", "--config", config)
    assert result.code == 0, result.stderr
    assert "start from one state" not in result.stderr
