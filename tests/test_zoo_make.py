"""The zoo reproduces itself: each zoo/*/make.sh runs the commands its card records, in the
order that writes the card, and the same last steps (zoo/lib.sh) build a tiny model whose
card describes exactly what was made."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.train.conftest import TINY_CONFIG

REPO = Path(__file__).resolve().parents[1]
ZOO = REPO / "zoo"
MODELS = ("pusht", "blockpush", "kitchen", "pusht-image")


def bash(script: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    """Run `script` in bash from `cwd`, `vqbet` being this interpreter's CLI, with one torch
    thread (on a 2-core machine shared with other work, several times faster than two)."""
    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    prelude = f'vqbet() {{ {shlex.quote(sys.executable)} -m vqbet_cli "$@"; }}\n'
    return subprocess.run(
        ["bash", "-c", prelude + script],
        cwd=cwd,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# ----- each make.sh against its card, with a stand-in for vqbet -----------------------------

# Logs each call's arguments; makes the folders later steps read: a run for `train`, and
# for `eval` a metrics.json where `vqbet eval` writes one (the run's eval/, or
# eval/zoo-NAME for zoo:NAME).
STAND_IN = """\
import json, os, sys, time
from pathlib import Path

args = sys.argv[1:]
call = {"args": args}


def option(name):
    return args[args.index(name) + 1] if name in args else None


if args[0] == "train":
    Path(option("--run")).mkdir(parents=True, exist_ok=True)
elif args[0] == "eval":
    policy = option("--policy")
    if policy is None:
        root = Path(option("--run")) / "eval"
    elif policy.startswith("zoo:"):
        root = Path("eval") / f"zoo-{policy[4:]}"
    else:
        root = Path(policy) / "eval"
    step = f"-step{option('--checkpoint')}" if option("--checkpoint") else ""
    seed, episodes = option("--seed"), option("--episodes")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder = root / f"{option('--env')}{step}-seed{seed}-n{episodes}-{stamp}"
    folder.mkdir(parents=True, exist_ok=True)
    record = {"env": option("--env"), "episodes": int(episodes), "seed0": int(seed)}
    (folder / "metrics.json").write_text(json.dumps(record))
    call["wrote"] = str(folder / "metrics.json")
with open(os.environ["VQBET_LOG"], "a") as log:
    log.write(json.dumps(call) + "\\n")
"""


def dry_run(name: str, tmp_path: Path) -> list[dict]:
    """Run zoo/NAME/make.sh with a stand-in for `vqbet` in a scratch copy of the zoo's
    scripts; every vqbet call in order: its arguments, and the metrics.json an evaluation
    wrote."""
    (tmp_path / "zoo" / name).mkdir(parents=True)
    shutil.copy(ZOO / "lib.sh", tmp_path / "zoo" / "lib.sh")
    shutil.copy(ZOO / name / "make.sh", tmp_path / "zoo" / name / "make.sh")
    (tmp_path / "vqbet_stand_in.py").write_text(STAND_IN)
    log = tmp_path / "calls.jsonl"
    stand_in = f"{shlex.quote(sys.executable)} {shlex.quote(str(tmp_path / 'vqbet_stand_in.py'))}"
    script = (
        f"export VQBET_LOG={shlex.quote(str(log))}\n"
        f'vqbet() {{ {stand_in} "$@"; }}\n'
        f"python() {{ echo 'make.sh runs vqbet only' >&2; return 1; }}\n"
        f"source zoo/{name}/make.sh\n"
    )
    result = subprocess.run(
        ["bash", "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    return [json.loads(line) for line in log.read_text().splitlines()]


def matches(recorded: str, executed: str) -> bool:
    """A card's command names a step; `STEP` stands for any training step."""
    pattern = re.escape(recorded).replace("STEP", r"\d+")
    return re.fullmatch(pattern, executed) is not None


@pytest.mark.parametrize("name", MODELS)
def test_make_sh_runs_the_commands_its_card_records_then_writes_the_card(
    name: str, tmp_path: Path
) -> None:
    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    card = json.loads((ZOO / name / "card.json").read_text())
    calls = dry_run(name, tmp_path)
    *steps, last = [call["args"] for call in calls]
    # The card is written last, by `zoo add` with the commands and evaluations it records.
    assert last[:2] == ["zoo", "add"] and "--force" in last
    assert last[last.index("--name") + 1] == name and last[last.index("--out") + 1] == f"zoo/{name}"
    flagged = [last[i + 1] for i, arg in enumerate(last) if arg == "--command"]
    assert flagged == card["commands"]
    given = [last[i + 1] for i, arg in enumerate(last) if arg == "--eval"]
    evals = [json.loads((tmp_path / path).read_text()) for path in given]
    assert [(e["env"], e["seed0"], e["episodes"]) for e in evals] == [
        (e["env"], e["seed0"], e["episodes"]) for e in card["evaluations"]
    ]
    # An evaluation of zoo:NAME is of the model the card describes: the same run (and
    # checkpoint) was exported just before it.
    shipped = (last[2], option(last, "--checkpoint"))
    for index, call in enumerate(calls):
        if call.get("wrote") in given and option(call["args"], "--policy") == f"zoo:{name}":
            exports = [c["args"] for c in calls[:index] if c["args"][:2] == ["zoo", "add"]]
            assert exports and (exports[-1][2], option(exports[-1], "--checkpoint")) == shipped
    # Every recorded command ran, in the card's order, before the card was written.
    executed = iter(shlex.join(["vqbet", *argv]) for argv in steps)
    for recorded in card["commands"]:
        assert any(matches(recorded, command) for command in executed), recorded
    # Its evaluations are copied over the shipped ones, under the same names.
    copied = sorted(p.name for p in (tmp_path / "zoo" / name / "eval").iterdir())
    assert copied == sorted(p.name for p in (ZOO / name / "eval").iterdir())


def option(args: list[str], name: str) -> str | None:
    return args[args.index(name) + 1] if name in args else None


@pytest.mark.parametrize("name", MODELS)
def test_the_scripts_a_card_records_exist(name: str) -> None:
    card = json.loads((ZOO / name / "card.json").read_text())
    for command in card["commands"]:
        words = shlex.split(command)
        if words[0] == "python":
            assert (REPO / words[1]).is_file(), command


# ----- a tiny model made the same way -------------------------------------------------------


def tiny_blockpush_config() -> str:
    """The tests' tiny config at BlockPush's shapes (chunk 1), with few steps."""
    cfg = yaml.safe_load(TINY_CONFIG)
    cfg["tokenizer"].update(chunk=1)
    cfg["policy"].update(obs_window=2)
    cfg["train"].update(steps=12, checkpoint_every=6, log_every=6)
    return yaml.safe_dump(cfg)


@pytest.mark.slow  # 10 to 30 s on a 2-core CPU
def test_a_tiny_model_made_like_the_zoo_has_a_card_of_what_was_made(tmp_path: Path) -> None:
    import numpy as np

    import vqbet_cli
    from vqbet_cli.artifacts.zoo_verify import verify_model
    from vqbet_cli.envs import make_env

    (tmp_path / "tiny.yaml").write_text(tiny_blockpush_config())
    commands = [
        "vqbet data collect --env blockpush --episodes 4 --out runs/data/tiny.zarr",
        "vqbet train --stage all --data runs/data/tiny.zarr --run runs/tiny --config tiny.yaml"
        " --device cpu",
        "vqbet eval --run runs/tiny --env blockpush --episodes 2 --seed 100000 --no-plots",
    ]
    quoted = " ".join(shlex.quote(c) for c in commands)
    script = "\n".join(
        [
            "set -euo pipefail",
            f"source {shlex.quote(str(ZOO / 'lib.sh'))}",
            *commands,
            "N2=$(latest_eval runs/tiny/eval blockpush 100000 2)",
            f"COMMANDS=({quoted})",
            'EVALS=("$N2")',
            'zoo_card runs/tiny zoo/tiny --name tiny --description "a tiny BlockPush model"',
            'echo "$N2"',
        ]
    )
    result = bash(script, tmp_path, timeout=600)
    assert result.returncode == 0, result.stderr
    metrics_path = tmp_path / result.stdout.strip().splitlines()[-1]
    metrics = json.loads(metrics_path.read_text())
    out = tmp_path / "zoo" / "tiny"
    card = json.loads((out / "card.json").read_text())

    assert (card["name"], card["env"], card["description"]) == (
        "tiny",
        "blockpush",
        "a tiny BlockPush model",
    )
    assert card["commands"] == commands
    assert card["training"]["steps"] == 12
    # The card's figures are the evaluation's, and the evaluation is shipped beside it.
    summary = {k: v for k, v in metrics.items() if k != "per_episode"}
    assert card["evaluations"] == [summary] and card["eval"] == summary
    assert (out / "eval" / "seed100000-n2.json").read_bytes() == metrics_path.read_bytes()
    # The hashes it names are those of the copied artefacts, and of the evaluated policy.
    shipped = {
        stage: json.loads((out / stage / "manifest.json").read_text())["content_hash"]
        for stage in ("tokenizer", "policy")
    }
    assert card["policy_hash"] == shipped["policy"] == metrics["policy_hash"]
    assert card["tokenizer_hash"] == shipped["tokenizer"]
    checks = verify_model(out)
    assert {c.folder for c in checks} >= {"tokenizer", "policy", "card.json", "eval"}
    assert [problem for c in checks for problem in c.problems] == []
    # And it acts.
    policy = vqbet_cli.load_policy(out, dtype="float64")
    obs, _ = make_env("blockpush").reset(seed=100000)
    action = policy.act(obs)
    assert action.shape == (2,) and np.all(np.isfinite(action))
