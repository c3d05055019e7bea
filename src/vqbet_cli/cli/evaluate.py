"""`vqbet eval`: closed-loop evaluation of a policy in its environment."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vqbet_cli.cli.common import (
    BACKEND_HELP,
    DEFAULT_BACKEND,
    DEFAULT_DTYPE,
    DTYPE_HELP,
    GOAL_DATA_HELP,
    GOALS_HELP,
    MASK_HELP,
    check_goal_options,
    err,
    out,
    print_json,
    progress_bar,
    require_at_least,
)
from vqbet_cli.cli.threads import THREADS_HELP, use_threads
from vqbet_cli.console import command_line

if TYPE_CHECKING:
    from vqbet_cli.evaluate.run import EvalOptions

HELP = """Evaluate a trained policy in closed loop from seeds seed .. seed+N-1.

For PushT: final coverage, max coverage and success rate; for BlockPush: p1 (a block in a
target), p2 (both) and the distribution of the 4 orders with its entropy; for Kitchen: tasks
completed per episode (tasks_mean, p1 .. p4 = at least k of 4), how often each task was
done and done first, and the entropy of the completion orders. Means come with
95% intervals, and the policy's per-step latency is measured. Results are printed and
written to the run's eval/ folder (for a zoo model, to ./eval/zoo-NAME/).

--run RUN --checkpoint all evaluates every checkpoint the run keeps (and policy/best/ when
its step is no longer kept) on the same seeds, writes each one's folder as --checkpoint
STEP would, and prints them ranked by the environment's main metric: choose on seeds other
than those you report. --since STEP keeps the sweep to the checkpoints from that step on.

Example: vqbet eval --policy zoo:pusht --env pusht --episodes 50 --seed 100000 --json"""


# `--checkpoint all`: every kept checkpoint of a run.
ALL = "all"
# The first seed of an evaluation, and of one that chooses between checkpoints: apart from
# each other, so that a choice is not judged on the seeds it was made on.
EVAL_SEED, SELECTION_SEED = 100000, 200000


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
    backend: str = DEFAULT_BACKEND,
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
    loaded = load_policy(
        source, device=device, sampling=chosen, checkpoint=checkpoint, dtype=dtype, backend=backend
    )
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
    seed: int = typer.Option(
        None,
        "--seed",
        help=(
            f"First environment seed (default {EVAL_SEED}; with --checkpoint all"
            f" {SELECTION_SEED}, apart from the seeds results are reported on)."
        ),
    ),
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
    backend: str = typer.Option(DEFAULT_BACKEND, "--backend", help=BACKEND_HELP),
    checkpoint: str = typer.Option(
        None,
        "--checkpoint",
        help=(
            "Evaluate the run's checkpoint of this training step, 'best' (--eval-every), or"
            " 'all': every kept checkpoint on the same seeds, ranked."
        ),
    ),
    goals: str = typer.Option(None, "--goals", help=GOALS_HELP),
    goal_data: Path = typer.Option(None, "--goal-data", help=GOAL_DATA_HELP),
    since: int = typer.Option(
        None,
        "--since",
        help="With --checkpoint all: only the checkpoints from this training step on.",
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
    from vqbet_cli.evaluate.run import EvalOptions, evaluate_policy

    if compare is not None:
        _compare(compare[0], compare[1], as_json)
        return
    if episodes < 1:
        raise UsageError("--episodes must be >= 1")
    if (batch is not None and batch < 1) or workers < 1:
        raise UsageError("--batch and --workers must be >= 1")
    require_at_least(0, seed=seed, sample_seed=sample_seed, since=since)
    if since is not None and checkpoint != ALL:
        raise UsageError(f"--since takes --checkpoint {ALL}")
    use_threads(threads, dtype, backend)
    from vqbet_cli.artifacts.policy import parse_checkpoint

    if seed is None:
        seed = SELECTION_SEED if checkpoint == ALL else EVAL_SEED
    sampling = sampling_options(
        temperature, chunk_mode, action_horizon, sample_seed, mask_dead_codes
    )
    options = EvalOptions(
        episodes,
        seed,
        batch,
        workers,
        compare_data=True,
        data=data,
        latency=True,
        plots=plots,
        command=command_line(),
    )
    check_goal_options(goals, goal_data)
    commander = None if goals is None else _goal_commander(goals, goal_data)
    if checkpoint == ALL:
        _sweep(
            run, policy, env, options, sampling, device, dtype, backend, as_json, since, commander
        )
        return
    step = parse_checkpoint(checkpoint)
    loaded, env, eval_root = open_policy(run, policy, device, sampling, env, step, dtype, backend)
    options = dataclasses.replace(options, out=eval_root, checkpoint=step)
    if commander is not None:
        options = commander(loaded, env, options)
    with progress_bar("evaluating", total=episodes) as bar:
        result = evaluate_policy(
            loaded, env, options, progress=lambda done, total: bar.update(done, total)
        )
    metrics, folder = result.metrics, result.folder
    if as_json:
        print_json({k: v for k, v in metrics.items() if k != "per_episode"})
    else:
        _print_table(metrics)
    err.print(f"wrote {folder}/metrics.json and {folder}/report.md", highlight=False)


def _sweep(
    run: Path | None,
    policy: str | None,
    env: str | None,
    options: EvalOptions,
    sampling: dict[str, Any],
    device: str,
    dtype: str,
    backend: str,
    as_json: bool,
    since: int | None = None,
    commander: Any = None,
) -> None:
    """`--checkpoint all`: every kept checkpoint of the run (from step `since` on) on the
    same seeds, ranked."""
    from vqbet_cli.cli.runopts import resolve_run
    from vqbet_cli.errors import UsageError
    from vqbet_cli.evaluate.sweep import sweep_checkpoints

    if policy is not None or run is None:
        raise UsageError(f"--checkpoint {ALL} takes the checkpoints of a --run")
    if env is not None:
        from vqbet_cli.envs.registry import get_spec

        get_spec(env)  # an unknown name is refused before any checkpoint is loaded
    root = resolve_run(run)
    options = dataclasses.replace(options, out=root / "eval")
    with progress_bar("evaluating checkpoints", total=None) as bar:

        def announce(index: int, total: int, checkpoint: int | str) -> Any:
            err.print(f"checkpoint {index}/{total}: {checkpoint}", highlight=False)
            before, whole = (index - 1) * options.episodes, total * options.episodes
            return lambda done, _: bar.update(before + done, whole)

        result = sweep_checkpoints(
            root,
            env,
            options,
            sampling=sampling,
            device=device,
            dtype=dtype,
            backend=backend,
            announce=announce,
            since=since or 0,
            goals=commander,
        )
    if as_json:
        print_json(result)
    else:
        _print_sweep(result)
    written = sum(row["eval"] is not None for row in result["checkpoints"])
    err.print(f"wrote {written} evaluations in {root / 'eval'}", highlight=False)


def _goal_commander(goals: str, data: Path | None) -> Any:
    """`(policy, env, options) -> options` commanding the goals `--goals` names, one per
    episode seed (drawn or read once, the same for every checkpoint of a sweep)."""

    def command(loaded: Any, env: str, options: Any) -> Any:
        from vqbet_cli.evaluate.goals import commanded_goals

        seeds = list(range(options.seed, options.seed + options.episodes))
        chosen, where = commanded_goals(goals, loaded, env, seeds, data)
        err.print(f"goals: {where}", highlight=False)
        return dataclasses.replace(options, goals=tuple(chosen), goals_from=where)

    return command


def _print_sweep(result: dict[str, Any]) -> None:
    from rich.table import Table

    metric = result["metric"]
    table = Table(
        "rank",
        "checkpoint",
        metric,
        "95% interval",
        "success rate",
        "seconds",
        title=(
            f"{result['env']}: checkpoints ranked by {metric}, {result['episodes']} episodes"
            f" from seed {result['seed0']}"
        ),
    )
    for rank, row in enumerate(result["checkpoints"], start=1):
        low_high = row["ci95"]
        success = row["success_rate"]
        table.add_row(
            str(rank),
            str(row["checkpoint"])
            + (f" (step {row['step']})" if row["checkpoint"] == "best" else ""),
            f"{row[metric]:.3f}",
            f"{low_high[0]:.3f} .. {low_high[1]:.3f}" if low_high else "-",
            f"{success:.3f}" if success is not None else "-",
            f"{row['seconds']:.1f}",
        )
    out.print(table)
    out.print(
        f"best: checkpoint {result['best_checkpoint']} (step {result['best_step']}),"
        f" {metric} {result[metric]:.3f}",
        highlight=False,
    )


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
