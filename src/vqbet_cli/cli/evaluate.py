"""`vqbet eval`: closed-loop evaluation of a policy in its environment."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import typer

from vqbet_cli.cli.common import err, out, print_json, progress_bar

HELP = """Evaluate a trained policy in closed loop from seeds seed .. seed+N-1.

For PushT: final coverage, max coverage and success rate; for BlockPush: p1 (a block in a
target), p2 (both) and the distribution of the 4 orders with its entropy. Means come with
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
) -> dict[str, Any]:
    """Sampling options given on the command line (None: the policy's recommendation)."""
    return {
        "temperature": temperature,
        "chunk_mode": chunk_mode,
        "action_horizon": action_horizon,
        "seed": sample_seed,
    }


def open_policy(
    run: Path | None,
    policy: str | None,
    device: str,
    sampling: dict[str, Any],
    env: str | None,
    checkpoint: int | None = None,
) -> tuple[Any, str, Path]:
    """The policy to run, its environment (the one named, else the policy's own) and where
    its evaluations go."""
    from vqbet_cli.cli.runopts import resolve_run
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import UsageError
    from vqbet_cli.models.policy import default_sampling, load_policy, resolve_policy_path

    if run is not None and policy is not None:
        raise UsageError("pass --run or --policy, not both")
    if checkpoint is not None and run is None:
        raise UsageError("--checkpoint takes a training step of a --run")
    source: str | Path = policy if policy is not None else resolve_run(run)
    chosen = default_sampling(resolve_policy_path(source), **sampling)
    loaded = load_policy(source, device=device, sampling=chosen, checkpoint=checkpoint)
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
    batch: int = typer.Option(50, "--batch", help="Environments stepped side by side."),
    threads: int = typer.Option(None, "--threads", help="torch CPU threads (default: torch's)."),
    checkpoint: int = typer.Option(
        None, "--checkpoint", help="Evaluate the run's policy checkpoint of this training step."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    from vqbet_cli.artifacts import atomic_write_text
    from vqbet_cli.errors import UsageError
    from vqbet_cli.evaluate.rollouts import measure_latency, run_episodes, summarise

    if episodes < 1:
        raise UsageError("--episodes must be >= 1")
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    sampling = sampling_options(temperature, chunk_mode, action_horizon, sample_seed)
    loaded, env, eval_root = open_policy(run, policy, device, sampling, env, checkpoint)
    seeds = list(range(seed, seed + episodes))
    start = time.perf_counter()
    with progress_bar("evaluating", total=episodes) as bar:
        results = run_episodes(
            loaded,
            env,
            seeds,
            batch_size=batch,
            progress=lambda done, total: bar.update(done, total),
        )
    metrics: dict[str, Any] = summarise(env, seeds, results)
    metrics["wall_s"] = round(time.perf_counter() - start, 2)
    metrics.update(measure_latency(loaded, env, seed))
    metrics["policy"] = loaded.info.get("path")
    metrics["policy_hash"] = loaded.info.get("content_hash")
    metrics["sampling"] = vars(loaded.sampling)
    metrics["per_episode"] = [e.summary() for e in results]
    step = f"-step{checkpoint}" if checkpoint is not None else ""
    eval_id = f"{env}{step}-seed{seed}-n{episodes}-{time.strftime('%Y%m%d-%H%M%S')}"
    folder = eval_root / eval_id
    atomic_write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    if as_json:
        print_json({k: v for k, v in metrics.items() if k != "per_episode"})
    else:
        _print_table(metrics)
    err.print(f"wrote {folder}/metrics.json", highlight=False)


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
    out.print(
        f"latency per step: p50 {m['latency_ms_p50']:.2f} ms, p99 {m['latency_ms_p99']:.2f} ms; "
        f"wall {m['wall_s']:.1f} s",
        highlight=False,
    )
