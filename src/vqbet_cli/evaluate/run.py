"""One closed-loop evaluation of a policy, as every command runs it.

`evaluate_policy` rolls the policy out from seeds `seed .. seed+N-1`, summarises the
episodes with the environment's metrics and outcome labels, and, as its options ask,
compares the outcomes with the data's, measures the per-step latency and writes
metrics.json, the plots and report.md into a new folder. `vqbet eval` (and its
`--checkpoint all`), `vqbet train --eval-every`, `vqbet ablate` and `vqbet quickstart` all
evaluate through it; `vqbet deploy`'s simulated rehearsal summarises its episodes with the
same `summarise`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vqbet_cli.evaluate.rollouts import (
    Episode,
    Progress,
    Timing,
    episode_outcomes,
    measure_latency,
    run_episodes,
    summarise,
)

if TYPE_CHECKING:
    from vqbet_cli.evaluate.datasets import DataSide
    from vqbet_cli.evaluate.goals import CommandedGoal
    from vqbet_cli.models.policy import Policy

__all__ = ["EvalOptions", "Evaluation", "evaluate_policy", "eval_folder_name", "find_data_side"]

METRICS_FILE = "metrics.json"
Note = Callable[[str], None]


@dataclass(frozen=True)
class EvalOptions:
    """What one evaluation runs, measures and writes."""

    episodes: int
    seed: int = 100000  # the first environment seed
    batch: int | None = None  # environments side by side; None: what fits (evaluate/budget.py)
    workers: int = 1
    # Compare the outcomes with a data set: `data` names its store; without it the
    # policy's training data, when it is still where it was and unchanged.
    compare_data: bool = False
    data: Path | None = None
    latency: bool = False  # measure the per-step time of act() on one environment
    # Write metrics.json, report.md (and the plots) into a new folder under this root.
    out: Path | None = None
    plots: bool = True  # with `out`: trajectories.png, data_vs_policy.png, scores.png
    checkpoint: int | str | None = None  # the checkpoint evaluated, named in the folder
    # Recorded in metrics.json and report.md; None: this process's command line.
    command: str | None = None
    # A goal-conditioned policy's commanded goals, one per seed (evaluate/goals.py), and
    # where they came from ("random" from a store, or a goals file), for metrics.json.
    goals: tuple[CommandedGoal, ...] | None = None
    goals_from: str | None = None


@dataclass
class Evaluation:
    """An evaluation's results."""

    # summarise(): the environment's metrics and the outcome distributions (and the data's).
    summary: dict[str, Any]
    # `summary` plus how the evaluation ran (timings, latency, policy, sampling, command,
    # per-episode results): what metrics.json holds.
    metrics: dict[str, Any]
    episodes: list[Episode]
    folder: Path | None = None  # where it was written, if it was


def evaluate_policy(
    policy: Policy,
    env: str,
    options: EvalOptions,
    *,
    progress: Progress | None = None,
    data_side: DataSide | None = None,
    note: Note | None = None,
) -> Evaluation:
    """Evaluate `policy` in environment `env` as `options` say.

    `data_side`: the data to compare with, already read (an evaluation of several policies
    on the same data reads it once); given, `options.data` and `compare_data` are not
    consulted. `note` receives one-line remarks (the data was not found, ...); default:
    printed on stderr.

    Rolling out changes nothing but the policy's own sampling state: without `out` nothing
    is written, and without `latency` and data nothing else is run or read."""
    from vqbet_cli.errors import UsageError

    if options.episodes < 1:
        raise UsageError("an evaluation needs at least 1 episode")
    seeds = list(range(options.seed, options.seed + options.episodes))
    plots = options.out is not None and options.plots
    if data_side is None and (options.compare_data or options.data is not None):
        data_side = find_data_side(options.data, policy.info, env, note)
    if options.batch is None:
        from vqbet_cli.evaluate.budget import default_batch_size

        batch = default_batch_size(env, options.episodes)
    else:
        batch = options.batch
    timing = Timing()
    start = time.perf_counter()
    # The plots need each step's observation (or, for camera observations, its state);
    # nothing else per step is kept.
    from vqbet_cli.envs.registry import get_spec

    traced = "states" if get_spec(env).plot_states is not None else "obs"
    episodes = run_episodes(
        policy,
        env,
        seeds,
        record=(traced,) if plots else False,
        batch_size=batch,
        workers=options.workers,
        progress=progress,
        timing=timing,
        goals=options.goals,
    )
    wall = time.perf_counter() - start
    labels = data_side.labels if data_side is not None else None
    summary = summarise(env, seeds, episodes, labels)
    metrics: dict[str, Any] = dict(summary)
    metrics["data"] = data_side.path if data_side is not None else None
    metrics["wall_s"] = round(wall, 2)
    metrics["policy_s"] = round(timing.policy_s, 2)
    metrics["env_s"] = round(timing.env_s, 2)
    metrics["batch"], metrics["workers"] = batch, options.workers
    # The episodes' backend: the latency measurement below runs one row, perhaps elsewhere.
    backend = policy.active_backend
    if options.latency:
        goal = options.goals[0] if options.goals else None
        metrics.update(measure_latency(policy, env, options.seed, goal=goal))
        metrics["latency_backend"] = policy.active_backend
    if options.goals is not None:
        metrics["goals"] = {"from": options.goals_from, "count": len(options.goals)}
    metrics["policy"] = policy.info.get("path")
    metrics["policy_hash"] = policy.info.get("content_hash")
    metrics["sampling"] = vars(policy.sampling)
    metrics["inference_dtype"] = policy.dtype_name
    metrics["inference_backend"] = backend
    metrics["command"] = options.command if options.command is not None else _command_line()
    metrics["per_episode"] = [e.summary() for e in episodes]
    folder = None
    if options.out is not None:
        folder = claim_folder(
            Path(options.out),
            eval_folder_name(env, options.seed, options.episodes, options.checkpoint),
        )
        _write(folder, policy, env, metrics, episodes, data_side, plots)
        if options.goals is not None:
            from vqbet_cli.evaluate.goals import GOALS_FILE, write_goals

            write_goals(folder / GOALS_FILE, env, options.goals)
    return Evaluation(summary, metrics, episodes, folder)


def eval_folder_name(
    env: str, seed: int, episodes: int, checkpoint: int | str | None = None
) -> str:
    """`ENV[-stepN]-seedS-nN-YYYYmmdd-HHMMSS`, the folder an evaluation is written to."""
    step = f"-step{checkpoint}" if checkpoint is not None else ""
    return f"{env}{step}-seed{seed}-n{episodes}-{time.strftime('%Y%m%d-%H%M%S')}"


def claim_folder(parent: Path, name: str) -> Path:
    """A new folder `parent/name`, or `name-2`, `name-3`... where an evaluation of the same
    second already holds it: created here, so that two evaluations never share one."""
    parent.mkdir(parents=True, exist_ok=True)
    for attempt in range(1, 1000):
        folder = parent / (name if attempt == 1 else f"{name}-{attempt}")
        try:
            folder.mkdir()
        except FileExistsError:
            continue
        return folder
    raise FileExistsError(f"{parent}: no free folder for {name}")


def find_data_side(
    data: Path | None, info: dict[str, Any], env: str, note: Note | None = None
) -> DataSide | None:
    """The data to compare with: the store named, else the policy's own training data when
    it is still where it was and unchanged, else the data side packed with the policy (a zoo
    model's data_side/, evaluate/packed_data.py) when it is of that data and of `env`; None
    (with a note) when there is none."""
    from vqbet_cli.errors import DataError
    from vqbet_cli.evaluate.datasets import read_data_side
    from vqbet_cli.evaluate.packed_data import packed_folder, packed_side_for

    tell = note or _note
    if data is not None:
        if not Path(data).exists():
            raise DataError(f"{data}: no such episode store")
        return read_data_side(Path(data), env)
    recorded = info.get("data")
    packed = packed_folder(info)
    if not recorded or not Path(recorded).exists():
        why = f"the training data ({recorded or 'unrecorded'}) is not here"
        if packed is not None:
            return packed_side_for(packed, info, env, tell, f"{why}; ")
        tell(f"note: {why}; pass --data to compare outcomes with it")
        return None
    side = read_data_side(Path(recorded), env)
    if info.get("data_fingerprint") and side.fingerprint != info["data_fingerprint"]:
        if packed is not None:
            return packed_side_for(packed, info, env, tell, f"{recorded} changed since training; ")
        tell(f"note: {recorded} changed since training; pass --data to compare with it anyway")
        return None
    return side


def _traced(spec: Any, episode: Any) -> Any:
    """The vectors an episode's plot draws: its observations, or its states' (cameras)."""
    import numpy as np

    if spec.plot_states is not None:
        return spec.plot_states(np.stack(episode.states))
    return np.stack(episode.obs)


def _write(
    folder: Path,
    policy: Policy,
    env: str,
    metrics: dict[str, Any],
    episodes: list[Episode],
    data_side: DataSide | None,
    plots: bool,
) -> None:
    """metrics.json, the plots and report.md in `folder`, each file written atomically."""

    from vqbet_cli import __version__
    from vqbet_cli.artifacts.files import atomic_write_text, sha256_file
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.evaluate.report import write_report

    atomic_write_text(folder / METRICS_FILE, json.dumps(metrics, indent=2) + "\n")
    written: list[Path] = []
    if plots:
        from vqbet_cli.evaluate.plots import Trajectory, write_eval_plots

        outcomes = episode_outcomes(env, episodes)
        spec = get_spec(env)
        trajectories = [
            Trajectory(_traced(spec, e), label)
            for e, label in zip(episodes, outcomes, strict=True)
            if e.obs or e.states
        ]
        score_key = spec.score
        scores = [float(e.final_info.get(score_key, 0.0)) for e in episodes]
        written = write_eval_plots(
            env,
            trajectories,
            data_side.trajectories if data_side is not None else None,
            scores,
            score_key,
            folder,
        )
    hashes = {
        "policy": metrics["policy_hash"],
        "tokenizer": policy.info.get("tokenizer_hash"),
        "data (fingerprint)": data_side.fingerprint if data_side is not None else None,
        METRICS_FILE: sha256_file(folder / METRICS_FILE),
    }
    write_report(folder, metrics, metrics["command"], __version__, hashes, written)


def _command_line() -> str:
    from vqbet_cli.console import command_line

    return command_line()


def _note(text: str) -> None:
    from vqbet_cli.console import err

    err.print(text, highlight=False)
