"""`vqbet ablate`: train and compare variants of a run's configuration."""

from __future__ import annotations

from pathlib import Path

import typer

from vqbet_cli.cli.common import err, out, print_json, require_at_least
from vqbet_cli.cli.threads import THREADS_HELP, use_threads
from vqbet_cli.console import command_line

HELP = """Train variants of a run (the paper's ablations) with the same budget and compare them.

Each option is one variant of the base run's configuration. Every variant, and the base
itself, is trained from --seeds seeds with --steps policy steps (default: the base's) and
evaluated on the same --episodes episodes; the base run is reused as the base arm of its own
seed when its budget matches. --mask-dead-codes trains nothing: it evaluates the base arms
with unseen code combinations masked.

Writes <base>/ablations/<id>/: table.md (mean and 95% interval over seeds, or over the
evaluation episodes with one seed; the paired difference to the base), bars.png,
results.json and a run directory per trained arm. Interrupted, the same command resumes
where it stopped.

To split a study across machines or sittings, --only ARMS (comma-separated variant names:
base, no-residual, beta-1, ...) trains and evaluates only those arms; the table is written
once every arm has a result (copy the arms/ folders together and run again). --adopt RUN
takes a run trained elsewhere with `vqbet train` as the arm it matches, refused unless it
was trained exactly as that arm would be.

--methods M1,M2 (names of `vqbet train --method`, or all) compares methods instead: each one
is trained on the base run's data with the base's budget and seeds, its config from its own
section of the base's config, and evaluated on the same episodes; the study goes to
<base>/comparisons/<id>/ and ranks the methods by the environment's main metric. --only,
--adopt, --seeds and the rest apply alike.

--launcher ray sends the arms to a Ray cluster (--ray-address, default: a Ray instance
started on this machine; Ray is the optional extra `ray`), each arm a task of --threads
CPUs that writes its run directory into the study's folder; arms that need another's
tokenizer or policy wait for it. The table is the one the local launcher writes for the
same arms and seeds. On several machines, the study's folder must be on a file system
every node sees.

Example: vqbet ablate --no-residual --beta 1

Example: vqbet ablate --run runs/bp --methods bc,bet --seeds 1 --episodes 100"""


# Where a base run keeps its studies: ablations of VQ-BeT, and comparisons of methods.
ABLATIONS, COMPARISONS = "ablations", "comparisons"


def register(app: typer.Typer) -> None:
    app.command("ablate", help=HELP)(ablate)


def ablate(
    run: Path = typer.Option(None, "--run", help="Base run (default: the newest)."),
    no_residual: bool = typer.Option(False, "--no-residual", help="Single-layer VQ."),
    beta: float = typer.Option(None, "--beta", help="Weight of the secondary code loss."),
    no_offset: bool = typer.Option(False, "--no-offset", help="Without the offset head."),
    chunk: int = typer.Option(None, "--chunk", help="Action chunk length."),
    autoregressive: bool = typer.Option(False, "--autoregressive", help="Autoregressive codes."),
    codebook_size: int = typer.Option(None, "--codebook-size", help="Codes per layer."),
    mask_dead_codes: bool = typer.Option(
        False, "--mask-dead-codes", help="Sample only code combinations the data used."
    ),
    data_fraction: float = typer.Option(
        None, "--data-fraction", help="Train on this share of the episodes."
    ),
    methods: str = typer.Option(
        None,
        "--methods",
        help="Compare these methods (comma-separated, as --method of train; or all) instead.",
    ),
    seeds: int = typer.Option(3, "--seeds", help="Training seeds per variant."),
    steps: int = typer.Option(None, "--steps", help="Policy training steps per arm."),
    episodes: int = typer.Option(50, "--episodes", help="Evaluation episodes per arm."),
    eval_seed: int = typer.Option(100000, "--eval-seed", help="First evaluation seed."),
    name: str = typer.Option(None, "--name", help="Study id (default: from the options)."),
    device: str = typer.Option("auto", "--device", help="cpu, cuda, mps or auto."),
    threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
    only: str = typer.Option(None, "--only", help="Run only these arms (comma-separated)."),
    adopt: list[Path] = typer.Option(
        None, "--adopt", help="A run trained elsewhere, standing in for the arm it matches."
    ),
    launcher: str = typer.Option(
        "local", "--launcher", help="local (arms one after another here) or ray."
    ),
    ray_address: str = typer.Option(
        None, "--ray-address", help="Ray cluster to send arms to (default: start one here)."
    ),
    force: bool = typer.Option(False, "--force", help="Replace an existing study of that id."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    from vqbet_cli.ablate.adopt import adopt_runs
    from vqbet_cli.ablate.study import (
        Study,
        parse_only,
        partial_note,
        prepare,
        run_study,
        study_id,
    )
    from vqbet_cli.ablate.summary import aggregate, ranking, table_rows, write_outputs
    from vqbet_cli.ablate.variants import method_variants, parse_methods, variants_from_options
    from vqbet_cli.artifacts.runs import load_run_config, locate_data
    from vqbet_cli.cli.runopts import resolve_run
    from vqbet_cli.device import resolve_device
    from vqbet_cli.errors import UsageError

    if launcher not in ("local", "ray"):
        raise UsageError(f"--launcher must be local or ray, not '{launcher}'")
    if ray_address is not None and launcher != "ray":
        raise UsageError("--ray-address goes with --launcher ray")
    if seeds < 1 or episodes < 1:
        raise UsageError("--seeds and --episodes must be >= 1")
    if steps is not None and steps < 1:
        raise UsageError("--steps must be >= 1")
    require_at_least(0, eval_seed=eval_seed)
    if name is not None and (not name or "/" in name or name.startswith(".")):
        raise UsageError("--name must be a plain folder name")
    use_threads(threads)
    base = resolve_run(run)
    base_cfg = load_run_config(base)
    located = locate_data(base_cfg.data, base)
    if located is None:
        raise UsageError(f"{base}: its data {base_cfg.data} is not there to train variants on")
    # Kept as recorded where it resolves as is, so a resumed study keeps its tokenizer keys.
    if located != Path(base_cfg.data):
        base_cfg.data = str(located)
    changes = {
        "no_residual": no_residual,
        "beta": beta,
        "no_offset": no_offset,
        "chunk": chunk,
        "autoregressive": autoregressive,
        "codebook_size": codebook_size,
        "mask_dead_codes": mask_dead_codes,
        "data_fraction": data_fraction,
    }
    if methods is not None:
        given = [k for k, v in changes.items() if v not in (None, False)]
        if given:
            raise UsageError(
                f"--methods compares methods; --{given[0].replace('_', '-')} varies VQ-BeT"
                " in an ablation of its own"
            )
        variants = method_variants(base_cfg, parse_methods(methods, base_cfg.goal.conditioned))
        kind, title = COMPARISONS, "Methods compared with"
    else:
        variants = variants_from_options(base_cfg, **changes)
        kind, title = ABLATIONS, "Ablation of"
    budget = steps if steps is not None else base_cfg.train.steps
    study_name = name or study_id(variants, seeds, budget, episodes)
    study = Study(
        base=base,
        base_cfg=base_cfg,
        folder=base / kind / study_name,
        variants=variants,
        seeds=[base_cfg.train.seed + i for i in range(seeds)],
        steps=budget,
        episodes=episodes,
        eval_seed=eval_seed,
        device=str(resolve_device(device)),
    )
    chosen = parse_only(study, only)
    study.adopted = adopt_runs(study, list(adopt or []))

    def announce(index: int, total: int, variant, seed: int, doing: str) -> None:  # noqa: ANN001
        err.print(f"arm {index}/{total}: {variant.label}, seed {seed}: {doing}", highlight=False)

    send = None
    if launcher == "ray":
        import torch

        from vqbet_cli.ablate.ray_launcher import ray_launcher

        # Each arm on as many threads as here (use_threads above), so that it computes the
        # same numbers.
        send = ray_launcher(ray_address, torch.get_num_threads(), announce)
    prepare(study, force)

    try:
        arms = run_study(study, announce, only=chosen, launcher=send)
    finally:
        if send is not None:
            from vqbet_cli.ablate.ray_launcher import shutdown

            shutdown()
    if (note := partial_note(study, arms)) is not None:
        err.print(note, highlight=False)
        if as_json:
            print_json({"complete": False, "arms_with_results": len(arms)})
        return
    summary = aggregate(arms, [v.name for v in variants])
    order = None
    if methods is not None and summary["metrics"]:
        order = ranking(summary)
        summary[f"rank_by_{summary['metrics'][0]}"] = order
    written = write_outputs(study.folder, study.plan(), summary, arms, command_line(), title)
    if as_json:
        print_json(summary)
    else:
        from rich.table import Table

        header, rows = table_rows(summary)
        table = Table(*header, title=f"{title[0].lower()}{title[1:]} {base}")
        for row in rows:
            table.add_row(*row)
        out.print(table)
        if order is not None:
            out.print(f"ranked by {summary['metrics'][0]}: {', '.join(order)}", highlight=False)
    err.print(f"wrote {', '.join(str(p) for p in written)}", highlight=False)
