"""Kill `vqbet train` with SIGKILL at random moments, resume it each time, compare the result.

A small BlockPush run (tokenizer and policy: `--stage all`) trains once without
interruption. The same run then trains again with `--resume`, started as a subprocess and
killed with SIGKILL at seeded random moments, and resumed after each kill until it ends:
one kill during start-up, some timed at random points of training, some aimed at
checkpoint writes (0 to 2 ms after a temporary checkpoint folder appears), of the
tokenizer's and of the policy's, and one at the final artefacts (the moment the last
checkpoint is in place).

After every kill, every `step_*` checkpoint folder must load. At the end, the policy's and
the tokenizer's weights must equal the uninterrupted run's bit for bit, the logs must hold
the same records, no temporary file may be left, and the last session's summary must
report the last logged loss. A JSON report says where each kill landed; the exit code is
0 when everything held.

    python benchmarks/reliability/kill_resume.py --kills 12 --seed 0 --out kill_resume.json
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
import yaml

from vqbet_cli.artifacts.checkpoint import AVERAGED_FILE, latest_checkpoint
from vqbet_cli.artifacts.files import load_tensors
from vqbet_cli.artifacts.logs import read_log
from vqbet_cli.artifacts.runs import LOCK_FILE

# A run small enough for a 2-core CPU in minutes, with checkpoints often enough that kills
# land between them and in them. The tokenizer's high dead-code threshold re-seeds codes at
# most steps, from its own generator: a resume that lost that generator's state shows.
CONFIG = """\
tokenizer:
  chunk: 1
  layers: 2
  codebook_size: 16
  dead_code_threshold: 5.0
  latent_dim: 32
  hidden_dim: 64
  steps: {tokenizer_steps}
  batch_size: 256
  holdout_fraction: 0.0
policy:
  obs_window: 3
  n_layer: 2
  n_head: 2
  n_embd: 32
  head_hidden: 32
train:
  steps: {steps}
  batch_size: 64
  warmup_steps: 20
  checkpoint_every: {checkpoint_every}
  log_every: 10
"""
STAGES = ("tokenizer", "policy")
# Log fields that measure time, not training: they differ between any two runs.
TIMING_FIELDS = ("elapsed_s", "samples_per_s")
FINAL_LOSS = re.compile(r"final loss (\S+)")


def vqbet(*args: object) -> list[str]:
    return [sys.executable, "-m", "vqbet_cli", *map(str, args)]


# ----- the run --------------------------------------------------------------------------------
def collect_demos(work: Path, episodes: int, seed: int) -> Path:
    out = work / "demos.zarr"
    command = vqbet(
        "data", "collect", "--env", "blockpush", "--episodes", episodes, "--seed", seed,
        "--out", out,
    )  # fmt: skip
    subprocess.run(command, check=True, capture_output=True)
    return out


def train_command(run: Path, data: Path, config: Path, threads: int) -> list[str]:
    return vqbet(
        "train", "--stage", "all", "--data", data, "--run", run, "--config", config,
        "--device", "cpu", "--threads", threads,
    )  # fmt: skip


def launch(command: list[str], logs: Path) -> subprocess.Popen:
    """The training in a process group of its own, so that a kill reaches all of it; its
    output goes to `logs`.out and .err."""
    with open(logs.with_suffix(".out"), "w") as out, open(logs.with_suffix(".err"), "w") as err:
        return subprocess.Popen(command, stdout=out, stderr=err, start_new_session=True)


def reference_run(command: list[str], run: Path, logs: Path, steps: int) -> dict[str, Any]:
    """Train uninterrupted, noting when each stage's loop began (its log appeared) and when
    the policy's last checkpoint was in place: the timeline timed kills are drawn from."""
    began = time.perf_counter()
    process = launch(command, logs)
    moments: dict[str, float] = {}
    watched = {
        "tokenizer_loop_start_s": run / "tokenizer" / "log.jsonl",
        "policy_loop_start_s": run / "policy" / "log.jsonl",
        "policy_last_checkpoint_s": checkpoint_dirs(run)["policy"] / f"step_{steps:07d}",
    }
    while process.poll() is None:
        for moment, path in watched.items():
            if moment not in moments and path.exists():
                moments[moment] = round(time.perf_counter() - began, 2)
        time.sleep(0.005)
    total = time.perf_counter() - began
    if process.returncode != 0:
        raise SystemExit(f"the reference run failed: {logs.with_suffix('.err').read_text()}")
    return {
        "wall_s": round(total, 2),
        **moments,
        "final_loss": final_loss(logs.with_suffix(".out").read_text()),
    }


def final_loss(stdout: str) -> str | None:
    found = FINAL_LOSS.search(stdout)
    return found[1].rstrip(",") if found else None


# ----- the kills ------------------------------------------------------------------------------
def plan_kills(count: int, rng: random.Random) -> list[dict[str, Any]]:
    """`count` kills in the order the run meets them: start-up, the tokenizer (timed and at
    a checkpoint write), the policy's training (timed at sorted random points of it, or
    aimed at a checkpoint write), the final artefacts."""
    if count < 4:
        raise SystemExit("--kills must be at least 4")
    middle = ["checkpoint" if rng.random() < 0.5 else "timed" for _ in range(count - 4)]
    kinds = ["startup", "tokenizer-timed", "tokenizer-checkpoint", *middle, "final"]
    return [{"kind": kind} for kind in kinds]


def hidden_entries(folder: Path) -> list[str]:
    if not folder.is_dir():
        return []
    return sorted(
        p.name for p in folder.iterdir() if p.name.startswith(".") and p.name != LOCK_FILE
    )


def checkpoint_dirs(run: Path) -> dict[str, Path]:
    return {stage: run / stage / "checkpoints" for stage in STAGES}


def stage_done(run: Path, stage: str) -> bool:
    return (run / stage / "manifest.json").exists()


def checkpoint_step(folder: Path) -> int:
    latest = latest_checkpoint(folder)
    return int(latest.name.split("_")[1]) if latest is not None else 0


class Trigger:
    """When to kill a session: a delay after launch (start-up) or after its stage's training
    loop began (its log was created or rewritten: timed), or the moment a checkpoint folder
    shows what was aimed at (a temporary checkpoint not there at launch, the last one)."""

    def __init__(self, kill: dict[str, Any], run: Path, steps: int):
        self.kind = kill["kind"]
        self.delay = kill.get("delay_s")
        stage = "tokenizer" if "tokenizer" in self.kind else "policy"
        self.folder = checkpoint_dirs(run)[stage]
        self.seen = set(hidden_entries(self.folder))
        self.final = checkpoint_dirs(run)["policy"] / f"step_{steps:07d}"
        self.log = run / stage / "log.jsonl"
        self.log_at_launch = file_identity(self.log)
        self.loop_began: float | None = None
        # A timed policy kill also fires once the log reaches the step it aimed at: on a
        # machine faster now than during the reference run, the delay alone would overshoot.
        self.target_step = round(kill["target"] * steps) if "target" in kill else None
        self.log_size, self.last_step = -1, 0

    def fired(self, elapsed: float) -> str | None:
        """What was seen when it is time to kill, else None."""
        if self.kind.endswith("checkpoint"):
            new = [n for n in hidden_entries(self.folder) if n.endswith(".partial")]
            fresh = [n for n in new if n not in self.seen]
            return f"saw {fresh[0]}" if fresh else None
        if self.kind == "final":
            return f"saw {self.final.name}" if (self.final / "state.json").exists() else None
        if self.kind == "startup":
            return f"{self.delay:.3f} s after launch" if elapsed >= self.delay else None
        if self.loop_began is None:
            if file_identity(self.log) == self.log_at_launch:
                return None
            self.loop_began = elapsed
        if elapsed - self.loop_began >= self.delay:
            return f"{self.delay:.3f} s after the {self.log.parent.name} loop began"
        if self.target_step is not None and self.logged_step() >= self.target_step:
            return f"the log reached step {self.target_step}"
        return None

    def logged_step(self) -> int:
        """The last step in the log (read again only when the log has grown)."""
        try:
            size = self.log.stat().st_size
        except FileNotFoundError:
            return 0
        if size != self.log_size:
            self.log_size = size
            records = read_log(self.log)
            self.last_step = records[-1]["step"] if records else 0
        return self.last_step


def file_identity(path: Path) -> tuple[int, int] | None:
    try:
        stat = path.stat()
    except FileNotFoundError:
        return None
    return stat.st_ino, stat.st_mtime_ns


def schedule(
    kill: dict[str, Any],
    run: Path,
    timing: dict[str, Any],
    steps: int,
    rng: random.Random,
    timed_left: int,
) -> None:
    """Give a timed kill its delay, from the reference run's timeline and how far the run
    has got; a kill aimed at the tokenizer whose tokenizer is done moves on to the policy,
    one aimed at the last checkpoint that is already there becomes a timed one.

    A timed policy kill aims at a random point of the training left, within its share of
    it (`timed_left`: this and the later timed kills), so that the kills spread over it."""
    if "tokenizer" in kill["kind"] and stage_done(run, "tokenizer"):
        kill["planned"], kill["kind"] = kill["kind"], kill["kind"].replace("tokenizer-", "")
    final = checkpoint_dirs(run)["policy"] / f"step_{steps:07d}"
    if kill["kind"] == "final" and final.exists():
        kill["planned"], kill["kind"] = "final", "timed"
    if kill["kind"] == "startup":  # from launch: imports, data, config, recovery
        kill["delay_s"] = rng.uniform(0.2, 0.9 * timing["tokenizer_loop_start_s"])
    elif kill["kind"] == "tokenizer-timed":  # from the tokenizer loop's start
        tokenizer_s = timing["policy_loop_start_s"] - timing["tokenizer_loop_start_s"]
        kill["delay_s"] = rng.uniform(0.05, 0.9) * tokenizer_s
    elif kill["kind"] == "timed":  # from the policy loop's start: to the target's step
        policy_s = timing["policy_last_checkpoint_s"] - timing["policy_loop_start_s"]
        done = checkpoint_step(checkpoint_dirs(run)["policy"]) / steps
        # Short of the end: the kills aimed at checkpoints and at the end come after.
        share = max(0.0, 0.9 - done) / max(1, timed_left)
        kill["target"] = done + rng.uniform(0.3, 1.0) * share
        kill["delay_s"] = (kill["target"] - done) * policy_s


def kill_session(
    command: list[str], run: Path, kill: dict[str, Any], logs: Path, rng: random.Random,
    timing: dict[str, Any], steps: int, poll_s: float, timed_left: int,
) -> dict[str, Any]:  # fmt: skip
    """Start a session and SIGKILL it when its trigger fires; what the kill left."""
    schedule(kill, run, timing, steps, rng, timed_left)
    trigger = Trigger(kill, run, steps)
    before = {stage: checkpoint_step(folder) for stage, folder in checkpoint_dirs(run).items()}
    at_launch = snapshot(run)
    began = time.perf_counter()
    process = launch(command, logs)
    seen = None
    while process.poll() is None:
        seen = trigger.fired(time.perf_counter() - began)
        if seen is not None:
            if kill["kind"].endswith("checkpoint"):  # somewhere inside the write
                time.sleep(rng.uniform(0.0, 0.002))
            os.killpg(process.pid, signal.SIGKILL)
            break
        time.sleep(poll_s)
    at = time.perf_counter() - began
    code = process.wait()
    record = {
        **{k: (round(v, 3) if isinstance(v, float) else v) for k, v in kill.items()},
        "killed": code == -signal.SIGKILL,
        "exit_code": code,
        "at_s": round(at, 3),
        "trigger": seen,
        "resumed_from": before,
    }
    return {**record, **inspect(run, at_launch)}


def written_folders(run: Path) -> list[Path]:
    """The folders a training writes in: where a kill's leftovers can be."""
    return [run, run / "tokenizer", run / "policy", *checkpoint_dirs(run).values()]


def snapshot(run: Path) -> dict[str, Any]:
    """What a session finds at launch: the hidden entries of its folders (an earlier
    kill's leftovers) and which files its logs are."""
    return {
        "hidden": {str(folder): set(hidden_entries(folder)) for folder in written_folders(run)},
        "logs": [file_identity(run / stage / "log.jsonl") for stage in STAGES],
    }


def inspect(run: Path, at_launch: dict[str, Any]) -> dict[str, Any]:
    """Where a kill landed and what it left, read from the run; and whether every
    checkpoint folder there loads (none is half-written)."""
    stage = "policy" if stage_done(run, "tokenizer") else "tokenizer"
    folder = run / stage
    log_steps = [r["step"] for r in read_log(folder / "log.jsonl")]
    leftovers = {
        str(path.relative_to(run)): names
        for path in written_folders(run)
        if (names := hidden_entries(path))
    }
    new = {  # left by this session, not by an earlier one
        name
        for path in written_folders(run)
        for name in hidden_entries(path)
        if name not in at_launch["hidden"][str(path)]
    }
    new_in_checkpoints = [n for n in new if n.startswith(".step_")]
    loop_began = [file_identity(run / s / "log.jsonl") for s in STAGES] != at_launch["logs"]
    if any(n.endswith(".partial") or ".old-" in n for n in new_in_checkpoints):
        landed = "checkpoint write"
    elif any(n.endswith(".pruning") for n in new_in_checkpoints):
        landed = "checkpoint pruning"
    elif new:
        landed = "artefact or log write"
    elif stage_done(run, "policy"):
        landed = "after the policy was written"
    elif log_steps and log_steps[-1] == training_steps(run, stage):
        landed = "after the last step"
    elif loop_began:
        landed = "training steps"
    else:
        landed = "start-up, before the training loop"
    return {
        "stage": stage,
        "last_logged_step": log_steps[-1] if log_steps else 0,
        "checkpoint_step": checkpoint_step(folder / "checkpoints"),
        "landed": landed,
        "torn_log_line": torn_last_line(folder / "log.jsonl"),
        "leftovers": leftovers,
        "checkpoints": checkpoints_load(run),
    }


def training_steps(run: Path, stage: str) -> int:
    config = yaml.safe_load((run / "config.yaml").read_text())
    return int(config["tokenizer" if stage == "tokenizer" else "train"]["steps"])


def torn_last_line(log: Path) -> bool:
    """Whether the kill cut the log's last line as it was written."""
    lines = [line for line in log.read_bytes().splitlines() if line.strip()] if log.exists() else []
    try:
        if lines:
            json.loads(lines[-1])
    except ValueError:
        return True
    return False


def checkpoints_load(run: Path) -> dict[str, Any]:
    """Every `step_*` folder of the run, loaded: its tensors and its state."""
    names, broken = [], []
    for folder in checkpoint_dirs(run).values():
        for path in sorted(folder.glob("step_*")) if folder.is_dir() else []:
            names.append(f"{path.parent.parent.name}/{path.name}")
            try:
                for file in ("model.safetensors", "state.safetensors"):
                    load_tensors(path / file)
                if (path / AVERAGED_FILE).exists():
                    load_tensors(path / AVERAGED_FILE)
                state = json.loads((path / "state.json").read_text())
                assert state["step"] == int(path.name.split("_")[1])
            except Exception as exc:  # anything at all: the folder does not load
                broken.append(f"{names[-1]}: {type(exc).__name__}: {exc}")
    return {"count": len(names), "all_load": not broken, "broken": broken}


# ----- the comparison -------------------------------------------------------------------------
def same_tensors(a: Path, b: Path) -> dict[str, Any]:
    first, second = load_tensors(a), load_tensors(b)
    differing = sorted(
        key
        for key in first.keys() | second.keys()
        if key not in first
        or key not in second
        or first[key].dtype != second[key].dtype
        or not torch.equal(first[key], second[key])
    )
    return {
        "tensors": len(first),
        "bit_identical": not differing and a.read_bytes() == b.read_bytes(),
        "differing": differing,
    }


def same_logs(a: Path, b: Path) -> bool:
    def training(path: Path) -> list[dict[str, Any]]:
        return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in read_log(path)]

    return training(a) == training(b)


def compare(reference: Path, resumed: Path) -> dict[str, Any]:
    return {
        "policy_weights": same_tensors(
            reference / "policy" / "weights.safetensors", resumed / "policy" / "weights.safetensors"
        ),
        "tokenizer_weights": same_tensors(
            reference / "tokenizer" / "weights.safetensors",
            resumed / "tokenizer" / "weights.safetensors",
        ),
        "logs_equal": all(
            same_logs(reference / stage / "log.jsonl", resumed / stage / "log.jsonl")
            for stage in STAGES
        ),
        "final_metrics_equal": summary_final(reference) == summary_final(resumed),
    }


def summary_final(run: Path) -> dict[str, Any]:
    return json.loads((run / "last_train.json").read_text())["policy"]["final"]


# ----- the command ----------------------------------------------------------------------------
def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[2:]),
    )  # fmt: skip
    parser.add_argument("--kills", type=int, default=12, help="SIGKILLs to send (>= 4).")
    parser.add_argument(
        "--seed", type=int, default=0, help="Seed of the kill moments and of the demos."
    )
    parser.add_argument("--out", type=Path, default=Path("kill_resume.json"), help="Report.")
    parser.add_argument("--work", type=Path, help="Folder for the runs (default: temporary).")
    parser.add_argument("--keep", action="store_true", help="Keep the runs afterwards.")
    parser.add_argument("--data", type=Path, help="A BlockPush store (default: collected).")
    parser.add_argument("--episodes", type=int, default=20, help="Demos to collect.")
    parser.add_argument("--steps", type=int, default=300, help="Policy training steps.")
    parser.add_argument("--tokenizer-steps", type=int, default=400, help="Tokenizer steps.")
    parser.add_argument("--checkpoint-every", type=int, default=25, help="Policy checkpoints.")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of training.")
    parser.add_argument("--poll-ms", type=float, default=1.0, help="How often to look.")
    return parser.parse_args()


def main() -> int:
    args = parse_args()
    began = time.perf_counter()
    work = args.work or Path(tempfile.mkdtemp(prefix="kill_resume."))
    work.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    data = args.data or collect_demos(work, args.episodes, args.seed)
    config = work / "config.yaml"
    config.write_text(
        CONFIG.format(
            steps=args.steps,
            tokenizer_steps=args.tokenizer_steps,
            checkpoint_every=args.checkpoint_every,
        )
    )
    reference, resumed = work / "reference", work / "resumed"
    for run in (reference, resumed):
        shutil.rmtree(run, ignore_errors=True)
    (work / "logs").mkdir(exist_ok=True)
    # Warm the caches first: a cold start would make the reference's start-up, which
    # times the kills, slower than the sessions'.
    warm = "import torch, vqbet_cli.train.stages, vqbet_cli.cli.app"
    subprocess.run([sys.executable, "-c", warm], check=True)
    print(f"reference run in {reference}", file=sys.stderr)
    command = train_command(reference, data, config, args.threads)
    timing = reference_run(command, reference, work / "logs" / "reference", args.steps)
    print(f"  {timing}", file=sys.stderr)

    command = [*train_command(resumed, data, config, args.threads), "--resume"]
    kills = []
    plan = plan_kills(args.kills, rng)
    for index, kill in enumerate(plan):
        timed_left = sum(k["kind"] in ("timed", "tokenizer-timed") for k in plan[index:])
        record = kill_session(
            command, resumed, kill, work / "logs" / f"session{index:02d}", rng, timing,
            args.steps, args.poll_ms / 1000, timed_left,
        )  # fmt: skip
        kills.append(record)
        print(
            f"kill {index + 1}: {record['kind']} at {record['at_s']} s, {record['stage']}"
            f" step {record['last_logged_step']} (checkpoint {record['checkpoint_step']}),"
            f" {record['landed']}; {record['checkpoints']['count']} checkpoints,"
            f" all load: {record['checkpoints']['all_load']}",
            file=sys.stderr,
        )
        if not record["killed"]:
            print("  the session ended before its kill: train for more steps", file=sys.stderr)
            break
    final_began = time.perf_counter()
    final = subprocess.run(command, capture_output=True, text=True)
    result = compare(reference, resumed) if final.returncode == 0 else {}
    leftovers = {
        str(path.relative_to(resumed)): names
        for path in written_folders(resumed)
        if (names := hidden_entries(path))
    }

    report = {
        "command": " ".join(map(str, command)),
        "config": yaml_config(config),
        "data": str(data),
        "kills_requested": args.kills,
        "kills_done": sum(k["killed"] for k in kills),
        "kills_in_checkpoint_writes": sum(k["landed"] == "checkpoint write" for k in kills),
        "kills_in_checkpoint_pruning": sum(k["landed"] == "checkpoint pruning" for k in kills),
        "kills_in_tokenizer": sum(k["killed"] and k["stage"] == "tokenizer" for k in kills),
        "every_checkpoint_loaded_after_every_kill": all(
            k["checkpoints"]["all_load"] for k in kills
        ),
        "reference": timing,
        "final_session": {
            "exit_code": final.returncode,
            "wall_s": round(time.perf_counter() - final_began, 2),
            "final_loss": final_loss(final.stdout),
            "stderr_tail": final.stderr[-2000:] if final.returncode else "",
        },
        "comparison": result,
        "leftovers_at_end": leftovers,
        "kills": kills,
        "seed": args.seed,
        "wall_s": round(time.perf_counter() - began, 1),
    }
    report["ok"] = bool(
        result
        and report["kills_done"] >= args.kills
        and report["every_checkpoint_loaded_after_every_kill"]
        and result["policy_weights"]["bit_identical"]
        and result["tokenizer_weights"]["bit_identical"]
        and result["logs_equal"]
        and result["final_metrics_equal"]
        and report["final_session"]["final_loss"] == timing["final_loss"]
        and not leftovers
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"{report['kills_done']} kills ({report['kills_in_checkpoint_writes']} in checkpoint"
        f" writes, {report['kills_in_checkpoint_pruning']} in pruning,"
        f" {report['kills_in_tokenizer']} in the tokenizer stage); policy weights"
        f" bit-identical: {result.get('policy_weights', {}).get('bit_identical')}; tokenizer:"
        f" {result.get('tokenizer_weights', {}).get('bit_identical')}; final loss"
        f" {report['final_session']['final_loss']} (uninterrupted {timing['final_loss']});"
        f" ok: {report['ok']}; {report['wall_s']} s; report: {args.out}"
    )
    if not args.keep and args.work is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if report["ok"] else 1


def yaml_config(path: Path) -> dict[str, Any]:
    return yaml.safe_load(path.read_text())


if __name__ == "__main__":
    sys.exit(main())
