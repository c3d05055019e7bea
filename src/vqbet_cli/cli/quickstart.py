"""`vqbet quickstart`: the whole pipeline on the embedded default task, in minutes."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import typer

from vqbet_cli.cli.common import err, out, progress_bar, require_at_least
from vqbet_cli.cli.threads import THREADS_HELP
from vqbet_cli.console import command_line

HELP = """Collect BlockPush demos with the scripted oracle, tokenize, train, evaluate.

BlockPush has 4 ways to succeed (which block to which target first) and the oracle picks
one at random in every demo. The closing table shows how often the demos and the trained
policy took each one, and the policy's p1 (a block in a target) and p2 (both). The defaults
finish in about 8 minutes on a 2-core CPU; --full trains the paper-sized run (~20 minutes).
The evaluation is written as `vqbet eval` writes it: metrics.json, plots and report.md in
a folder under OUT/run/eval/.

Example: vqbet quickstart --out quickstart/"""

# Demos collected, training recipe and evaluation episodes for the quick and the full run.
QUICK = {"episodes": 1000, "recipe": "blockpush_quick", "eval_episodes": 50}
FULL = {"episodes": 1000, "recipe": "blockpush", "eval_episodes": 100}
# A little action noise in the demos shows the policy how to recover from overshooting a
# target (zoo:blockpush's recipe; docs/results.md).
DEMO_NOISE = 0.003
# BlockPush's recommended sampling, chosen on seeds 200000.. with zoo:blockpush's run.
SAMPLING = {"temperature": 1.0}
EVAL_SEED = 100000


def register(app: typer.Typer) -> None:
    app.command("quickstart", help=HELP)(quickstart)


def quickstart(
    dest: Path = typer.Option(Path("quickstart"), "--out", help="Folder for every artefact."),
    full: bool = typer.Option(False, "--full", help="The paper-sized run instead (slow)."),
    workers: int = typer.Option(2, "--workers", help="Processes collecting demos."),
    device: str = typer.Option("auto", "--device", help="cpu, cuda, mps or auto."),
    threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
    force: bool = typer.Option(False, "--force", help="Replace an earlier quickstart in --out."),
) -> None:
    from vqbet_cli.artifacts.files import atomic_write_text, ensure_writable_target
    from vqbet_cli.artifacts.loader import SAMPLING_FILE, load_policy
    from vqbet_cli.cli.train import run_stages
    from vqbet_cli.collect.episodes import collect_episodes
    from vqbet_cli.config import dump_yaml
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.envs.blockpush.env import N_MODES, mode_name
    from vqbet_cli.evaluate.report import REPORT
    from vqbet_cli.evaluate.run import EvalOptions, evaluate_policy
    from vqbet_cli.recipes import recipe_path

    require_at_least(1, threads=threads)  # before the demos are collected; set for training
    plan = FULL if full else QUICK
    data, run = dest / "blockpush.zarr", dest / "run"
    for path in (data, run):
        ensure_writable_target(path, force)
    start = time.perf_counter()
    timings: dict[str, float] = {}

    err.print(f"1/4 collecting {plan['episodes']} oracle demos into {data}", highlight=False)
    with progress_bar("collecting", total=plan["episodes"]) as bar:
        collected = collect_episodes(
            "blockpush",
            data,
            plan["episodes"],
            noise=DEMO_NOISE,
            workers=workers,
            force=force,
            progress=lambda done, total: bar.update(done, total),
        )
    timings["collect_s"] = time.perf_counter() - start

    err.print(f"2/4 and 3/4: tokenizer and policy in {run}", highlight=False)
    if force and run.exists():
        import shutil

        shutil.rmtree(run)
    run_stages(
        "all",
        run=run,
        data=data,
        config=recipe_path(plan["recipe"]),
        device=device,
        resume=False,
        force=force,
        threads=threads,
    )
    timings["train_s"] = time.perf_counter() - start - timings["collect_s"]
    atomic_write_text(run / SAMPLING_FILE, dump_yaml(SAMPLING))

    err.print(f"4/4 evaluating on {plan['eval_episodes']} new seeds", highlight=False)
    policy = load_policy(run, device=device)
    # As `vqbet eval --run RUN --data DATA` evaluates: metrics.json, plots and report.md.
    options = EvalOptions(
        plan["eval_episodes"],
        EVAL_SEED,
        data=data,
        latency=True,
        out=run / "eval",
        command=command_line(),
    )
    with progress_bar("evaluating", total=options.episodes) as bar:
        evaluation = evaluate_policy(
            policy, "blockpush", options, progress=lambda done, total: bar.update(done, total)
        )
    metrics, eval_dir = evaluation.metrics, evaluation.folder
    assert eval_dir is not None
    timings["eval_s"] = time.perf_counter() - start - timings["collect_s"] - timings["train_s"]
    timings["total_s"] = time.perf_counter() - start

    store = EpisodeStore.open(data)
    demo_modes = [0] * N_MODES
    for mode, ok in zip(store.meta("mode"), store.meta("success"), strict=True):
        if ok and 0 <= mode < N_MODES:
            demo_modes[int(mode)] += 1
    summary: dict[str, Any] = {
        "data": str(data),
        "run": str(run),
        "eval": str(eval_dir / "metrics.json"),
        "report": str(eval_dir / REPORT),
        "demos": {"episodes": collected.episodes, "success_rate": collected.success_rate},
        "demo_mode_counts": demo_modes,
        "policy_mode_counts": metrics["mode_counts"],
        "mode_entropy_bits": metrics["mode_entropy_bits"],
        "p1": metrics["p1"],
        "p2": metrics["p2"],
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
    }
    atomic_write_text(dest / "summary.json", json.dumps(summary, indent=2) + "\n")
    _print_summary(summary, [mode_name(m) for m in range(N_MODES)])


def _print_summary(s: dict[str, Any], names: list[str]) -> None:
    from rich.table import Table

    demo_total = max(1, sum(s["demo_mode_counts"]))
    policy_total = max(1, sum(s["policy_mode_counts"]))
    table = Table("mode", "demos", "policy", title="BlockPush: which block went where first")
    for name, d, p in zip(names, s["demo_mode_counts"], s["policy_mode_counts"], strict=True):
        table.add_row(name, f"{d} ({d / demo_total:.0%})", f"{p} ({p / policy_total:.0%})")
    out.print(table)
    p1, p2 = s["p1"], s["p2"]
    out.print(
        f"policy: p1 {p1['mean']:.2f} ({p1['ci95_low']:.2f} .. {p1['ci95_high']:.2f}), "
        f"p2 {p2['mean']:.2f} ({p2['ci95_low']:.2f} .. {p2['ci95_high']:.2f}), "
        f"mode entropy {s['mode_entropy_bits']:.2f} bits of 2; "
        f"{s['timings_s']['total_s']:.0f} s in all",
        highlight=False,
    )
    out.print(
        f"demos {s['data']}\nrun (tokenizer/, policy/) {s['run']}\nevaluation {s['eval']}"
        f"\nreport (metrics, outcomes of demos and policy, plots) {s['report']}",
        highlight=False,
    )
