"""`vqbet eval`: closed-loop evaluation of a policy in its environment."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from vqbet_cli.cli.common import (
    DEFAULT_DTYPE,
    DTYPE_HELP,
    MASK_HELP,
    command_line,
    err,
    out,
    print_json,
    progress_bar,
    require_at_least,
)
from vqbet_cli.cli.threads import THREADS_HELP, use_threads

HELP = """Evaluate a trained policy in closed loop from seeds seed .. seed+N-1.

For PushT: final coverage, max coverage and success rate; for BlockPush: p1 (a block in a
target), p2 (both) and the distribution of the 4 orders with its entropy; for Kitchen: tasks
completed per episode (tasks_mean, p1 .. p4 = at least k of 4), how often each task was
done and done first, and the entropy of the completion orders. Means come with
95% intervals, and the policy's per-step latency is measured. Results are printed and
written to the run's eval/ folder (for a zoo model, to ./eval/zoo-NAME/).

Example: vqbet eval --policy zoo:pusht --env pusht --episodes 50 --seed 100000 --json"""


def register(app: typer.Typer) -> None:
    app.command("eval", help=HELP)(evaluate)


def sampling_options(
    temperature: float | None,
    chunk_mode: str | None,
    action_horizon: int | None,
    sample_seed: int | None,
    mask_dead_codes: bool | None = None,
) -> dict[str, Any]:
    """Sampling options given on the command line (None: the policy's recommendation)."""
    return {
        "temperature": temperature,
        "chunk_mode": chunk_mode,
        "action_horizon": action_horizon,
        "seed": sample_seed,
        "mask_dead_codes": mask_dead_codes,
    }


def open_policy(
    run: Path | None,
    policy: str | None,
    device: str,
    sampling: dict[str, Any],
    env: str | None,
    checkpoint: int | None = None,
    dtype: str = DEFAULT_DTYPE,
) -> tuple[Any, str, Path]:
    """The policy to run, its environment (the one named, else the policy's own) and where
    its evaluations go."""
    from vqbet_cli.artifacts.loader import default_sampling, load_policy
    from vqbet_cli.artifacts.zoo import resolve_policy_path
    from vqbet_cli.cli.runopts import resolve_run
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import UsageError

    if run is not None and policy is not None:
        raise UsageError("pass --run or --policy, not both")
    if checkpoint is not None and run is None:
        raise UsageError("--checkpoint takes a training step of a --run")
    source: str | Path = policy if policy is not None else resolve_run(run)
    chosen = default_sampling(resolve_policy_path(source), **sampling)
    loaded = load_policy(source, device=device, sampling=chosen, checkpoint=checkpoint, dtype=dtype)
    env = env or loaded.env
    if env is None:
        raise UsageError("the policy does not name its environment; pass --env")
    get_spec(env)
    if str(source).startswith("zoo:"):
        return loaded, env, Path("eval") / f"zoo-{str(source)[4:]}"
    return loaded, env, Path(source) / "eval"


def evaluate(
    run: Path = typer.Option(None, "--run", help="Run directory (default: the newest)."),
    policy: str = typer.Option(None, "--policy", help="A policy folder or zoo:NAME."),
    env: str = typer.Option(None, "--env", help="Environment (default: the policy's)."),
    episodes: int = typer.Option(50, "--episodes", help="Number of rollouts."),
    seed: int = typer.Option(100000, "--seed", help="First environment seed."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda, mps or auto."),
    temperature: float = typer.Option(
        None,
        "--temperature",
        help="Code sampling temperature, 0 = argmax (default: the policy's sampling.yaml, else 1).",
    ),
    chunk_mode: str = typer.Option(
        None, "--chunk-mode", help="average (closed loop) or receding (default: the policy's)."
    ),
    action_horizon: int = typer.Option(
        None, "--action-horizon", help="Receding: actions per prediction."
    ),
    sample_seed: int = typer.Option(None, "--sample-seed", help="Seed of the policy's sampling."),
    mask_dead_codes: bool = typer.Option(
        None, "--mask-dead-codes/--no-mask-dead-codes", help=MASK_HELP
    ),
    batch: int = typer.Option(
        None,
        "--batch",
        help=(
            "Environments stepped side by side (default: as many as fit in 2 GB or half the"
            " available memory, at most 50; 1 = one episode at a time)."
        ),
    ),
    workers: int = typer.Option(
        1, "--workers", help="Processes stepping the environments (1 = in this process)."
    ),
    threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
    dtype: str = typer.Option(DEFAULT_DTYPE, "--dtype", help=DTYPE_HELP),
    checkpoint: str = typer.Option(
        None,
        "--checkpoint",
        help="Evaluate the run's checkpoint of this training step, or 'best' (--eval-every).",
    ),
    data: Path = typer.Option(
        None,
        "--data",
        help="Episode store whose outcomes to compare with (default: the policy's training data).",
    ),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Write trajectory plots."),
    compare: tuple[Path, Path] | None = typer.Option(
        None,
        "--compare",
        help="Print two evaluations (eval folders or metrics.json) side by side; runs nothing.",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    from vqbet_cli.errors import UsageError

    if compare is not None:
        _compare(compare[0], compare[1], as_json)
        return
    if episodes < 1:
        raise UsageError("--episodes must be >= 1")
    if (batch is not None and batch < 1) or workers < 1:
        raise UsageError("--batch and --workers must be >= 1")
    require_at_least(0, seed=seed, sample_seed=sample_seed)
    use_threads(threads)
    from vqbet_cli.artifacts.policy import parse_checkpoint

    step = parse_checkpoint(checkpoint)
    sampling = sampling_options(
        temperature, chunk_mode, action_horizon, sample_seed, mask_dead_codes
    )
    loaded, env, eval_root = open_policy(run, policy, device, sampling, env, step, dtype)
    options = EvalOptions(episodes, seed, batch, workers, data, plots)
    metrics, folder = run_evaluation(loaded, env, eval_root, options, step)
    if as_json:
        print_json({k: v for k, v in metrics.items() if k != "per_episode"})
    else:
        _print_table(metrics)
    err.print(f"wrote {folder}/metrics.json and {folder}/report.md", highlight=False)


@dataclass
class EvalOptions:
    episodes: int
    seed: int
    batch: int | None = None  # None: what fits in memory (evaluate/budget.py)
    workers: int = 1
    data: Path | None = None
    plots: bool = True


def run_evaluation(
    loaded: Any, env: str, eval_root: Path, options: EvalOptions, checkpoint: Any = None
) -> tuple[dict[str, Any], Path]:
    """Roll out, measure, compare with the data, and write metrics.json, plots and
    report.md into a new folder under `eval_root`."""
    import numpy as np

    from vqbet_cli import __version__
    from vqbet_cli.artifacts.files import atomic_write_text, sha256_file
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.evaluate.budget import default_batch_size
    from vqbet_cli.evaluate.report import write_report
    from vqbet_cli.evaluate.rollouts import (
        Timing,
        episode_outcomes,
        measure_latency,
        run_episodes,
        summarise,
    )

    seeds = list(range(options.seed, options.seed + options.episodes))
    batch = options.batch or default_batch_size(env, options.episodes)
    timing = Timing()
    start = time.perf_counter()
    with progress_bar("evaluating", total=options.episodes) as bar:
        results = run_episodes(
            loaded,
            env,
            seeds,
            # The plots need each step's observation; nothing else per step is kept.
            record=("obs",) if options.plots else False,
            batch_size=batch,
            workers=options.workers,
            progress=lambda done, total: bar.update(done, total),
            timing=timing,
        )
    wall = time.perf_counter() - start
    data_side = _data_side(options.data, loaded.info, env)
    labels = data_side.labels if data_side is not None else None
    metrics: dict[str, Any] = summarise(env, seeds, results, labels)
    metrics["data"] = data_side.path if data_side is not None else None
    metrics["wall_s"] = round(wall, 2)
    metrics["policy_s"] = round(timing.policy_s, 2)
    metrics["env_s"] = round(timing.env_s, 2)
    metrics["batch"], metrics["workers"] = batch, options.workers
    metrics.update(measure_latency(loaded, env, options.seed))
    metrics["policy"] = loaded.info.get("path")
    metrics["policy_hash"] = loaded.info.get("content_hash")
    metrics["sampling"] = vars(loaded.sampling)
    metrics["inference_dtype"] = loaded.dtype_name
    metrics["command"] = command_line()
    metrics["per_episode"] = [e.summary() for e in results]
    step = f"-step{checkpoint}" if checkpoint is not None else ""
    eval_id = f"{env}{step}-seed{options.seed}-n{options.episodes}-{time.strftime('%Y%m%d-%H%M%S')}"
    folder = eval_root / eval_id
    atomic_write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    written: list[Path] = []
    if options.plots:
        from vqbet_cli.evaluate.plots import Trajectory, write_eval_plots

        outcomes = episode_outcomes(env, results)
        trajectories = [
            Trajectory(np.stack(e.obs), label)
            for e, label in zip(results, outcomes, strict=True)
            if e.obs
        ]
        score_key = get_spec(env).score
        scores = [float(e.final_info.get(score_key, 0.0)) for e in results]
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
        "tokenizer": loaded.info.get("tokenizer_hash"),
        "data (fingerprint)": data_side.fingerprint if data_side is not None else None,
        "metrics.json": sha256_file(folder / "metrics.json"),
    }
    write_report(folder, metrics, metrics["command"], __version__, hashes, written)
    return metrics, folder


def _data_side(data: Path | None, info: dict[str, Any], env: str) -> Any:
    """The data to compare with: the one named, else the policy's own training data when it
    is still where it was and unchanged; None (with a note) when there is none."""
    from vqbet_cli.errors import DataError
    from vqbet_cli.evaluate.datasets import read_data_side

    if data is not None:
        if not Path(data).exists():
            raise DataError(f"{data}: no such episode store")
        return read_data_side(Path(data), env)
    recorded = info.get("data")
    if not recorded or not Path(recorded).exists():
        err.print(
            f"note: the training data ({recorded or 'unrecorded'}) is not here;"
            " pass --data to compare outcomes with it",
            highlight=False,
        )
        return None
    side = read_data_side(Path(recorded), env)
    if info.get("data_fingerprint") and side.fingerprint != info["data_fingerprint"]:
        err.print(
            f"note: {recorded} changed since training; pass --data to compare with it anyway",
            highlight=False,
        )
        return None
    return side


def _compare(a: Path, b: Path, as_json: bool) -> None:
    from rich.table import Table

    from vqbet_cli.evaluate.report import compare_rows, read_metrics

    left, right = read_metrics(a), read_metrics(b)
    rows = compare_rows(left, right)
    if as_json:
        print_json(
            {
                "a": str(a),
                "b": str(b),
                "metrics": [{"metric": m, "a": va, "b": vb, "diff": d} for m, va, vb, d in rows],
            }
        )
        return

    def cell(value: float | None, signed: bool = False) -> str:
        if value is None:
            return "-"
        return f"{value:+.4g}" if signed else f"{value:.4g}"

    table = Table("metric", f"A: {a}", f"B: {b}", "B - A", title="evaluations compared")
    for metric, va, vb, diff in rows:
        table.add_row(metric, cell(va), cell(vb), cell(diff, signed=True))
    out.print(table)
    for key in ("outcomes", "data_outcomes"):
        if key in left or key in right:
            out.print(f"{key}: A {left.get(key)}  B {right.get(key)}", highlight=False)


def _print_table(m: dict[str, Any]) -> None:
    from rich.table import Table

    table = Table(
        "metric",
        "mean",
        "95% interval",
        title=f"{m['env']}: {m['episodes']} episodes from seed {m['seed0']}",
    )
    for key, v in m.items():
        if isinstance(v, dict) and "ci95_low" in v:
            table.add_row(key, f"{v['mean']:.3f}", f"{v['ci95_low']:.3f} .. {v['ci95_high']:.3f}")
    out.print(table)
    if "mode_counts" in m:
        out.print(
            f"modes of completed rollouts: {m['mode_counts']}, "
            f"entropy {m['mode_entropy_bits']:.2f} bits",
            highlight=False,
        )
    if m.get("outcomes") or m.get("data_outcomes"):
        data = m.get("data_outcomes")
        out.print(
            f"outcomes: policy {m['outcomes']} ({m['entropy_bits']:.2f} bits)"
            + (f"; data {data} ({m['data_entropy_bits']:.2f} bits)" if data is not None else "")
            + (
                f"; data at the policy's sample size {m['data_entropy_bits_matched']:.2f} bits"
                if m.get("data_entropy_bits_matched") is not None
                else ""
            ),
            highlight=False,
        )
    out.print(
        f"latency per step: p50 {m['latency_ms_p50']:.2f} ms, p99 {m['latency_ms_p99']:.2f} ms; "
        f"wall {m['wall_s']:.1f} s (policy {m['policy_s']:.1f} s, environments {m['env_s']:.1f} s)",
        highlight=False,
    )
