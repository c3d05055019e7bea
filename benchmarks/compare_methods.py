"""Train every method on a base run's data with the base's budget and seeds, evaluate all on
the same episodes, and rank them by the environment's main metric.

    python benchmarks/compare_methods.py --run runs/bp-n003 \
        [--methods bc,bet,diffusion-c,diffusion-t] [--seeds 1] [--steps N] [--episodes 100]
        [--only diffusion-t] [--adopt runs/pusht-diffusion-t]

The base run's own method (VQ-BeT) is the reference; each other method reads its section
(`bc:`, `bet:`, `diffusion:`) of the base's config, so set those to the task's shapes. The
study lives in `<run>/comparisons/<id>/` (table.md, bars.png, results.json, one run per
arm) and resumes where it stopped when run again, as `vqbet ablate` does.

A study can be split: `--only M1,M2` trains and evaluates only those methods' arms (the
table is written once every arm has a result), and `--adopt RUN` takes a run trained with
`vqbet train` elsewhere as the arm it matches, refused unless it was trained exactly as that
arm would be (method, its config section, budget, seed, data).
"""

from __future__ import annotations

import argparse
import json
import sys

from vqbet_cli.ablate.adopt import adopt_runs
from vqbet_cli.ablate.study import Study, parse_only, partial_note, prepare, run_study
from vqbet_cli.ablate.summary import aggregate, table_rows, write_outputs
from vqbet_cli.ablate.variants import method_variants
from vqbet_cli.artifacts.runs import load_run_config
from vqbet_cli.errors import VqbetError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--methods", default="bc,bet,diffusion-c,diffusion-t")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=100000)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--only", default=None, help="comma-separated methods to run now")
    parser.add_argument("--adopt", action="append", default=[], metavar="RUN")
    args = parser.parse_args()
    try:
        compare(args)
    except VqbetError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(error.exit_code)


def compare(args: argparse.Namespace) -> None:
    from pathlib import Path

    base = Path(args.run)
    cfg = load_run_config(base)
    variants = method_variants(cfg, [m for m in args.methods.split(",") if m])
    steps = args.steps or cfg.train.steps
    names = "+".join(v.name for v in variants[1:])
    study = Study(
        base=base,
        base_cfg=cfg,
        folder=base / "comparisons" / f"{names}_s{args.seeds}_n{steps}_e{args.episodes}",
        variants=variants,
        seeds=[cfg.train.seed + i for i in range(args.seeds)],
        steps=steps,
        episodes=args.episodes,
        eval_seed=args.eval_seed,
        device=args.device,
    )
    only = parse_only(study, args.only)
    study.adopted = adopt_runs(study, [Path(r) for r in args.adopt])
    prepare(study, force=False)
    arms = run_study(
        study,
        lambda i, n, v, s, doing: print(f"arm {i}/{n}: {v.label}, seed {s}: {doing}"),
        only=only,
    )
    if (note := partial_note(study, arms)) is not None:
        print(note)
        return
    summary = aggregate(arms, [v.name for v in variants])
    main_metric = summary["metrics"][0]
    order = sorted(summary["variants"], key=lambda v: -summary["variants"][v][main_metric]["mean"])
    summary["rank_by_" + main_metric] = order
    command = " ".join(["python", "benchmarks/compare_methods.py", *sys.argv[1:]])
    write_outputs(study.folder, study.plan(), summary, arms, command, "Methods compared with")
    header, rows = table_rows(summary)
    print(" | ".join(header))
    for row in rows:
        print(" | ".join(row))
    print(json.dumps({"rank_by_" + main_metric: order}))


if __name__ == "__main__":
    main()
