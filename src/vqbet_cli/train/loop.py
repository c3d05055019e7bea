"""The training loop every stage shares: steps, schedule, progress, log, checkpoints, resume."""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import torch

from vqbet_cli.artifacts.checkpoint import (
    KEEP,
    latest_checkpoint,
    load_checkpoint,
    rank_state,
    recover_checkpoints,
    remove_checkpoint,
    save_checkpoint,
)
from vqbet_cli.artifacts.logs import last_logged_metrics, trim_log
from vqbet_cli.data.demonstrations import BatchSampler
from vqbet_cli.distributed import (
    barrier,
    current_world,
    gather_objects,
    mean_over_ranks,
    state_digest,
)
from vqbet_cli.errors import ArtifactError
from vqbet_cli.train.average import WeightAverage

StepFn = Callable[[torch.Tensor], tuple[torch.Tensor, dict[str, float]]]


class LoopHook(Protocol):
    """Work the loop runs between optimisation steps (the periodic evaluation).

    A hook must leave the model's weights, its train/eval mode and the global RNG as it
    found them, so that training goes on as it would have without it.
    """

    def start(self, step: int) -> None:
        """Called once, with the step training begins from: 0, or the resumed checkpoint's."""

    def after_step(self, step: int) -> None:
        """Called after each step, once that step's log line and checkpoint are written."""


@dataclass
class LoopResult:
    steps: int
    seconds: float  # training wall time, summed over resumed sessions
    samples_per_s: float  # over all processes
    last_metrics: dict[str, float]
    processes: int = 1
    # Each process's hash of its final weights: all equal, or the training fails.
    rank_digests: list[str] = field(default_factory=list)


def cosine_lr(base: float, step: int, total: int, warmup: int) -> float:
    """Linear warm-up, then cosine decay to a tenth of the base rate."""
    if step < warmup:
        return base * (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return base * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))))


def train_loop(
    *,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    sampler: BatchSampler,
    step_fn: StepFn,
    steps: int,
    lr: float,
    warmup: int,
    grad_clip: float,
    checkpoint_dir: Path,
    checkpoint_every: int,
    log_path: Path,
    log_every: int,
    resume: bool,
    description: str,
    keep_checkpoints: int = KEEP,
    hook: LoopHook | None = None,
    average: WeightAverage | None = None,
    generators: dict[str, torch.Generator] | None = None,
) -> LoopResult:
    """Run `steps` optimisation steps; Ctrl-C saves a checkpoint before it propagates.
    `average` follows the weights after every step and is checkpointed with them, as are
    the step function's own random `generators`.

    In a distributed training (distributed.py) every process runs this loop on its own
    shard with `sampler.batch_size` rows a step; rank 0 alone writes checkpoints (with
    every process's sampler and generators), the log and the progress, and runs the hook.
    An interrupt there writes no checkpoint (the others may be gone): --resume continues
    from the last periodic one.

    A fresh run (not `resume`) removes the checkpoints and log of an earlier training in
    `checkpoint_dir`: resuming from them, or pruning this run's newer steps in favour of
    their higher ones, would mix two trainings."""
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from vqbet_cli.console import err

    world = current_world()
    start_step, elapsed = 0, 0.0
    averaged = None if average is None else average.model
    if world.main:
        recover_checkpoints(checkpoint_dir)  # what a killed session left
    barrier()
    if resume and (ckpt := latest_checkpoint(checkpoint_dir)) is not None:
        start_step, sampler_state, extra = load_checkpoint(
            ckpt, model, optimizer, averaged, generators, world.rank, world.size
        )
        sampler.load_state(sampler_state)
        elapsed = float(extra.get("elapsed_s", 0.0))
        if world.main:
            trim_log(log_path, start_step)
    elif world.main:
        for stale in sorted(Path(checkpoint_dir).glob("step_*")):
            remove_checkpoint(stale)
        log_path.unlink(missing_ok=True)
    barrier()
    log_path.parent.mkdir(parents=True, exist_ok=True)
    rows_per_step = sampler.batch_size * world.size
    metrics: dict[str, float] = {}
    step = start_step
    session_start = time.perf_counter()
    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
    ]

    def checkpoint() -> None:
        ranks = gather_objects(rank_state(sampler.state(), generators))
        if world.main:
            save_checkpoint(
                checkpoint_dir,
                step,
                model,
                optimizer,
                sampler.state(),
                {"elapsed_s": elapsed + time.perf_counter() - session_start},
                keep=keep_checkpoints,
                averaged=averaged,
                generators=generators,
                other_ranks=ranks[1:],
            )
        barrier()

    hook = hook if world.main else None
    model.train()
    with (
        open(log_path, "a") if world.main else contextlib.nullcontext() as log,
        Progress(
            *columns, console=err, transient=True, disable=not (err.is_terminal and world.main)
        ) as bar,
    ):
        task = bar.add_task(description, total=steps, completed=step, info="")
        try:
            if hook is not None:
                hook.start(step)
            while step < steps:
                for group in optimizer.param_groups:
                    group["lr"] = cosine_lr(lr, step, steps, warmup)
                loss, metrics = step_fn(sampler.next())
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
                optimizer.step()
                if average is not None:
                    average.update(model, step)
                step += 1
                run_s = elapsed + time.perf_counter() - session_start
                rate = (
                    (step - start_step)
                    * rows_per_step
                    / max(1e-9, time.perf_counter() - session_start)
                )
                logging_step = step % log_every == 0 or step == steps
                if logging_step:  # every process, at the same steps
                    metrics = mean_over_ranks(metrics)
                if logging_step and log is not None:
                    record = {
                        "step": step,
                        "lr": optimizer.param_groups[0]["lr"],
                        "samples_per_s": round(rate, 1),
                        "elapsed_s": round(run_s, 2),
                        **{k: round(v, 6) for k, v in metrics.items()},
                    }
                    log.write(json.dumps(record) + "\n")
                    log.flush()
                bar.update(
                    task,
                    completed=step,
                    info=f"loss {metrics.get('loss', float('nan')):.4f} {rate:.0f} samples/s",
                )
                if step % checkpoint_every == 0 or step == steps:
                    checkpoint()
                if hook is not None:
                    hook.after_step(step)
        except KeyboardInterrupt:
            if not world.distributed:
                checkpoint()
            raise
    seconds = elapsed + time.perf_counter() - session_start
    done = steps - start_step
    session = time.perf_counter() - session_start
    if done > 0:
        rate = done * rows_per_step / max(session, 1e-9)
    else:  # resumed with nothing left to do: the rate the run trained at
        rate = steps * rows_per_step / max(elapsed, 1e-9)
    digests = gather_objects(state_digest(model)) if world.distributed else []
    if len(set(digests)) > 1:
        raise ArtifactError(
            f"{description}: the {world.size} training processes ended with different"
            f" weights ({', '.join(digests)}); nothing was saved"
        )
    # The last step is always logged: its line gives the final metrics, the same (to the
    # log's rounding) whether the run was resumed or not, even when this session trained
    # no step at all (resumed from its last checkpoint).
    logged = last_logged_metrics(log_path) if world.main else None
    return LoopResult(steps, seconds, rate, logged or metrics, world.size, digests)
