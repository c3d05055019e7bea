"""`vqbet train`: train the tokenizer and the GPT policy, or a baseline policy."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from vqbet_cli.cli.common import err, out, require_at_least
from vqbet_cli.cli.threads import THREADS_HELP, use_threads
from vqbet_cli.models.methods import get_method, method_names

if TYPE_CHECKING:
    from vqbet_cli.config import RunConfig

# Starts the training of a run on several processes; returns the first failure's exit code.
Launch = Callable[[Path], int]

BASELINES = [name for name in method_names() if not get_method(name).needs_tokenizer]
# Their run config sections, each once (both diffusion methods read `diffusion:`).
SECTIONS = ", ".join(dict.fromkeys(f"`{get_method(name).section}:`" for name in BASELINES))

HELP = f"""Train VQ-BeT: the tokenizer (--stage vq), the GPT policy (--stage gpt) or both (all).

--stage gpt loads the run's tokenizer, frozen, and refuses one whose hash is not the one
the run recorded. Checkpoints are written every `checkpoint_every` steps; --resume
continues from the last one and gives the same result as an uninterrupted run, bit for
bit, even after a kill (SIGKILL, a power cut) at any moment. One training at a time holds
a run: a second one started on it is refused.

--eval-every N runs the policy in closed loop in the data's environment every N steps (and
at the last), from seeds --eval-seed .. +--eval-episodes; each result is a line of
policy/evals.jsonl, and the best by the environment's main metric is kept in policy/best/
(`load_policy(run, checkpoint="best")`, `vqbet zoo add RUN --checkpoint best`).

--method {"|".join(BASELINES)} trains a baseline instead of VQ-BeT (the config's
`method`, else vqbet), from the config's section of that name ({SECTIONS}).
Baselines have no tokenizer: --stage gpt and all train their policy, --stage vq is refused.

--cameras img,wrist --state agent_pos trains on camera frames (the store's uint8 image
keys) beside state keys, through the image encoder of the config's `observation.encoder`,
end to end (docs/cameras.md); the policy is then evaluated in the environment that serves
those cameras (PushT: pusht-image).

--goal-window G conditions the policy on a goal: G observations read as tokens before its
window (the paper's conditional formulation; config section `goal`). Training takes each
window's goal from its own episode: its last G steps (--goal-source final, the paper's), a
segment after the window (--goal-source future), the steps where the episode next
reaches a named sub-goal (--goal-source subgoal: Kitchen's tasks), or the steps where it
first reached each sub-goal, in order (--goal-source sequence: which tasks, and in which
order); where the environment builds commanded goals from the scene (BlockPush),
--goal-source scene trains on the goal it would build for each episode's start and the
command the episode fulfilled. With --eval-every, the evaluations command goals drawn from
the run's held-out episodes (as `vqbet eval --goals random`), built as the training's were.

--precision bf16 trains the policy with its matrix products in bfloat16 (autocast; weights,
optimiser and checkpoints stay float32): faster on CPUs with AVX-512 BF16 or AMX and on
Ampere or newer GPUs. The tokenizer always trains and encodes in float32.

--nproc N trains on N processes of this machine with torch.distributed
(DistributedDataParallel; gloo on CPU, NCCL on CUDA, one GPU each): every process
takes batch_size / N rows a step from its own shard of the data, so the batch is the
config's. Rank 0 writes the run; --resume needs the same N. On several machines, start
the same command under torchrun on each, with --run on a shared file system (docs/distributed.md).

Example: vqbet train --stage all --data pusht.zarr --run runs/pusht --steps 20000"""


def register(app: typer.Typer) -> None:
    app.command("train", help=HELP)(train)


def train(
    ctx: typer.Context,
    stage: str = typer.Option("all", "--stage", help="vq, gpt or all."),
    run: Path = typer.Option(None, "--run", help="Run directory (default: newest, or new)."),
    data: Path = typer.Option(None, "--data", help="Episode store to train on."),
    config: Path = typer.Option(None, "--config", help="Run config (YAML)."),
    method: str = typer.Option(
        None, "--method", help=f"{', '.join(method_names())} (default: config's)."
    ),
    steps: int = typer.Option(None, "--steps", help="Policy training steps."),
    batch_size: int = typer.Option(None, "--batch-size", help="Policy batch size."),
    device: str = typer.Option("auto", "--device", help="cpu, cuda, mps or auto."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the last checkpoint."),
    seed: int = typer.Option(None, "--seed", help="Random seed."),
    eval_every: int = typer.Option(
        None, "--eval-every", help="Evaluate the policy every N steps and keep the best (0: off)."
    ),
    eval_episodes: int = typer.Option(
        None, "--eval-episodes", help="Episodes per evaluation (default 20)."
    ),
    eval_seed: int = typer.Option(
        None, "--eval-seed", help="First environment seed of the evaluations (default 200000)."
    ),
    precision: str = typer.Option(
        None, "--precision", help="fp32, or bf16 for mixed precision (default: config's)."
    ),
    cameras: str = typer.Option(
        None, "--cameras", help="Camera keys the policy sees, comma-separated (img,wrist)."
    ),
    state: str = typer.Option(
        None, "--state", help="State keys beside the cameras, comma-separated (agent_pos)."
    ),
    goal_window: int = typer.Option(
        None,
        "--goal-window",
        help="Goal observations the policy is conditioned on (0: unconditional; default 0).",
    ),
    goal_source: str = typer.Option(
        None,
        "--goal-source",
        help="Training goals by hindsight: final (the episode's last steps), future, subgoal,"
        " sequence or scene.",
    ),
    threads: int = typer.Option(None, "--threads", help=THREADS_HELP),
    nproc: int = typer.Option(
        1, "--nproc", help="Training processes on this machine (torch.distributed)."
    ),
    force: bool = typer.Option(False, "--force", help="Replace existing stage artefacts."),
) -> None:
    from vqbet_cli.errors import UsageError

    if stage not in ("vq", "gpt", "all"):
        raise UsageError(f"--stage must be vq, gpt or all, not '{stage}'")
    if method is not None:
        get_method(method)  # an unknown name is refused before anything is written
    require_at_least(1, nproc=nproc)
    run_stages(
        stage,
        run=run,
        data=data,
        config=config,
        device=device,
        resume=resume,
        force=force,
        method=method,
        threads=threads,
        launch=_launcher(ctx, nproc, threads),
        train={
            "steps": steps,
            "batch_size": batch_size,
            "seed": seed,
            "eval_every": eval_every,
            "eval_episodes": eval_episodes,
            "eval_seed": eval_seed,
            "precision": precision,
        },
        observation={"cameras": _keys(cameras), "state": _keys(state)},
        goal={"window": goal_window, "source": goal_source},
    )


def _launcher(ctx: typer.Context, nproc: int, threads: int | None) -> Launch | None:
    """With --nproc N > 1: what starts N processes of this same command on a run (the
    run named, so that every process trains the one this process resolved)."""
    if nproc == 1:
        return None
    from vqbet_cli.train.launch import launch_processes, threads_per_process

    argv = ["train"]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if param.name in ("nproc", "run", "threads") or value is None or value is False:
            continue
        flag = param.opts[0]
        argv += [flag] if value is True else [flag, str(value)]
    argv += ["--threads", str(threads_per_process(nproc, threads))]
    return lambda run: launch_processes(nproc, [*argv, "--run", str(run)])


def _keys(listed: str | None) -> list[str] | None:
    """A comma-separated option's keys (None where the option was not given)."""
    if listed is None:
        return None
    return [key.strip() for key in listed.split(",") if key.strip()]


def run_stages(
    stage: str,
    *,
    run: Path | None,
    data: Path | None,
    config: Path | None,
    device: str,
    resume: bool,
    force: bool,
    method: str | None = None,
    threads: int | None = None,
    launch: Launch | None = None,
    **overrides: dict[str, Any],
) -> None:
    """Resolve the run, config and method, then train the requested stages in order, on
    `threads` torch CPU threads (None: torch's default). `launch`: train on several
    processes, started by it once everything is checked, instead of in this one.

    Under a launcher (torchrun) each process runs this; rank 0 alone holds the run's lock
    and writes its config, the others wait for it."""
    import contextlib
    import dataclasses

    from vqbet_cli.artifacts.files import ensure_writable_target
    from vqbet_cli.artifacts.runs import (
        POLICY,
        TOKENIZER,
        discard_empty_run,
        new_run_dir,
        recover_run,
        save_run_config,
    )
    from vqbet_cli.cli.runopts import build_config, resolve_run
    from vqbet_cli.data.demonstrations import fit_observation
    from vqbet_cli.distributed import barrier, launched_world, leave_world
    from vqbet_cli.errors import UsageError
    from vqbet_cli.train.lock import run_lock

    world = launched_world()
    if world.distributed and run is None:
        raise UsageError("under torchrun, name the run with --run: every process trains it")
    if not world.main:  # rank 0 speaks for the training
        out.quiet = err.quiet = True
    if launch is None:  # else the processes it starts choose theirs
        use_threads(threads)
    # A method without a tokenizer trains from scratch at --stage gpt as at all, so its
    # run need not exist yet.
    guess = get_method(_requested_method(method, config, run))
    needs_run = stage == "gpt" and guess.needs_tokenizer
    named_here = run is None and not needs_run and data is not None
    if named_here:
        run = new_run_dir(None, data)  # named now, announced once the config is checked
    run = resolve_run(run, must_exist=needs_run)
    cfg = build_config(run, data, config, overrides)
    if method is not None:
        cfg = dataclasses.replace(cfg, method=method)
        cfg.validate()  # what the method needs of the rest (a goal window)
    cfg = dataclasses.replace(cfg, observation=fit_observation(cfg.observation, cfg.data))
    chosen = get_method(cfg.method)
    if stage == "vq" and not chosen.needs_tokenizer:
        raise UsageError(
            f"--stage vq: method {chosen.name} has no tokenizer; use --stage gpt or all"
        )
    # The method's section checked (or the method refused) up front, and saved as the
    # method reads it (the diffusion backbone its name sets).
    cfg = dataclasses.replace(cfg, **{chosen.section: chosen.config(cfg)})
    tokenizer_stage = stage in ("vq", "all") and chosen.needs_tokenizer
    if stage in ("gpt", "all") and cfg.train.eval_every:
        _check_eval_env(cfg)  # refused before the tokenizer trains
    if stage in ("gpt", "all") and cfg.goal.conditioned:
        from vqbet_cli.data.goals import check_goal_source
        from vqbet_cli.data.store import EpisodeStore

        # Refused before the tokenizer trains.
        check_goal_source(cfg.goal.source, EpisodeStore.open(cfg.data).env)
    if stage in ("gpt", "all"):
        from vqbet_cli.device import resolve_device
        from vqbet_cli.train.precision import check_precision

        # Refused before the tokenizer trains, not after.
        check_precision(cfg.train.precision, resolve_device(device))
    if not resume:
        if tokenizer_stage:
            ensure_writable_target(run / TOKENIZER / "manifest.json", force)
        if stage in ("gpt", "all"):
            ensure_writable_target(run / POLICY / "manifest.json", force)
    created = not run.exists()
    if launch is not None:
        if created and named_here:
            err.print(f"new run: {run}", highlight=False)
        if code := launch(run):
            raise typer.Exit(code)
        return
    if world.distributed:
        from vqbet_cli.device import resolve_device
        from vqbet_cli.distributed import join_world

        join_world(resolve_device(device))
    # One training at a time in a run: a second is refused before it changes anything.
    with run_lock(run) if world.main else contextlib.nullcontext():
        if world.main:
            recover_run(run)  # what a killed training left half-written
            save_run_config(run, cfg)
        if created and named_here:
            err.print(f"new run: {run}", highlight=False)
        barrier()
        try:
            _train_stages(run, cfg, device, resume, tokenizer_stage, stage)
        except BaseException:
            if created and world.main:
                discard_empty_run(run)
            raise
        finally:
            leave_world()


def _train_stages(
    run: Path, cfg: RunConfig, device: str, resume: bool, tokenizer_stage: bool, stage: str
) -> None:
    """Train the chosen stages of `run` and write its summary."""
    from vqbet_cli.artifacts.files import atomic_write_text
    from vqbet_cli.artifacts.runs import POLICY
    from vqbet_cli.distributed import current_world
    from vqbet_cli.train.stages import train_policy, train_tokenizer

    summary: dict[str, Any] = {"run": str(run)}
    if tokenizer_stage:
        metrics = train_tokenizer(run, cfg, device, resume=resume)
        summary["tokenizer"] = {k: metrics[k] for k in ("train", "holdout") if k in metrics}
        _print_tokenizer(metrics)
    if stage in ("gpt", "all"):
        metrics = train_policy(run, cfg, device, resume=resume)
        summary["policy"] = metrics
        out.print(
            f"policy: {metrics['training']['steps']} steps in "
            f"{metrics['training']['seconds']:.0f} s "
            f"({metrics['training']['samples_per_s']:.0f} samples/s), final loss "
            f"{metrics['final'].get('loss', float('nan')):.4f}",
            highlight=False,
        )
        if "evals" in metrics:
            evals = metrics["evals"]
            out.print(
                f"best policy: step {evals['best_step']}, {evals['metric']} "
                f"{evals['best_value']:.3f} ({run / POLICY / 'best'})",
                highlight=False,
            )
    out.print(f"wrote {run}", highlight=False)  # silent on ranks other than 0
    if current_world().main:
        atomic_write_text(run / "last_train.json", json.dumps(summary, indent=2) + "\n")


def _requested_method(method: str | None, config: Path | None, run: Path | None) -> str:
    """The method to train: --method, else the YAML config's, else the run's, else vqbet."""
    from vqbet_cli.config import load_yaml

    if method is not None:
        return method
    if config is not None and "method" in (recipe := load_yaml(config)):
        return str(recipe["method"])
    if run is not None and (run / "config.yaml").exists():
        return str(load_yaml(run / "config.yaml").get("method", "vqbet"))
    return "vqbet"


def _check_eval_env(cfg: Any) -> None:
    # Refused before any stage trains, not when the first evaluation comes.
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.envs.registry import camera_env
    from vqbet_cli.train.stages import check_periodic_evaluation

    env = EpisodeStore.open(cfg.data).env
    env = camera_env(env) if cfg.observation.has_cameras else env
    check_periodic_evaluation(cfg, env)
    if cfg.goal.conditioned:  # the data gives the goals: refused now if it cannot
        import numpy as np

        from vqbet_cli.train.stages import periodic_goals

        periodic_goals(cfg, env, np.zeros(0, dtype=np.int64))


def _print_tokenizer(metrics: dict[str, Any]) -> None:
    for split in ("train", "holdout"):
        if split in metrics:
            m = metrics[split]
            usage = ", ".join(
                f"{layer['codes_used']} codes (perplexity {layer['perplexity']:.1f})"
                for layer in m["layers"]
            )
            out.print(
                f"tokenizer {split}: L1 {m['recon_l1']:.3f} per dimension, layers: {usage}; "
                f"{m['distinct_code_combinations']} code combinations",
                highlight=False,
            )
