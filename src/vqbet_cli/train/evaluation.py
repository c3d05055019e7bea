"""Closed-loop evaluation during policy training (`vqbet train --eval-every N`).

Every N steps, and at the last, the policy as it is then runs in the data's environment
from fixed seeds. Each result is a line of `policy/evals.jsonl`; the best one by the
environment's main metric is kept as a complete policy artefact in `policy/best/`.
Evaluating changes nothing about training: the weights, train/eval modes and random
number generators are left as they were, so a run gives the same final policy with or
without it.
"""

from __future__ import annotations

import json
import random
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from vqbet_cli.artifacts.files import atomic_write_text
from vqbet_cli.artifacts.logs import read_log, trim_log
from vqbet_cli.artifacts.policy import BEST, best_step
from vqbet_cli.config import TrainConfig
from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.evaluate.run import EvalOptions, evaluate_policy
from vqbet_cli.models.policy import Policy, SamplingConfig
from vqbet_cli.models.vqbet import VQBeT
from vqbet_cli.stats import metric_mean

if TYPE_CHECKING:
    from vqbet_cli.evaluate.goals import CommandedGoal

EVALS_FILE = "evals.jsonl"

# Keys of an evaluation's summary that describe the evaluation rather than measure the policy.
_NOT_METRICS = ("env", "episodes", "seed0", "success_rate")

# Writes `model`, as it is at `step`, to policy/best/ with its evaluation record.
SaveBest = Callable[[VQBeT, int, dict[str, Any]], None]

# The inference dtype of the evaluations during training (see `PeriodicEvaluation`).
TRAINING_EVAL_DTYPE = "float64"


def evaluation_env(env: str | None) -> str:
    """The registered environment periodic evaluation runs in; refused before training."""
    from vqbet_cli.envs.registry import ENVS, env_names

    if not env:
        raise UsageError(
            "--eval-every: the data does not name its environment (store attribute 'env'),"
            " so there is nothing to evaluate in"
        )
    if env not in ENVS:
        raise UsageError(
            f"--eval-every: the data's environment '{env}' is not registered"
            f" (known: {', '.join(env_names())})"
        )
    return env


def eval_seeds(train: TrainConfig) -> list[int]:
    """The environment seeds of every periodic evaluation of a run."""
    return list(range(train.eval_seed, train.eval_seed + train.eval_episodes))


def is_eval_step(step: int, train: TrainConfig) -> bool:
    """Whether training evaluates after `step`: every `eval_every` steps and at the last."""
    return (
        train.eval_every > 0 and step > 0 and (step % train.eval_every == 0 or step == train.steps)
    )


def eval_record(step: int, summary: dict[str, Any], metric: str) -> dict[str, Any]:
    """One line of evals.jsonl: the step, the main metric and the other scalar metrics' means."""
    value = metric_mean(summary.get(metric))
    if value is None:
        raise ArtifactError(f"the evaluation of {summary.get('env')} gave no metric '{metric}'")
    others = {
        key: mean
        for key, raw in summary.items()
        if key not in (*_NOT_METRICS, metric) and (mean := metric_mean(raw)) is not None
    }
    return {
        "step": step,
        "metric": metric,
        "value": value,
        "success_rate": metric_mean(summary.get("success_rate")),
        "episodes": summary.get("episodes"),
        "seed0": summary.get("seed0"),
        "metrics": others,
    }


def best_record(records: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The first record with the highest value: a later tie does not replace the best."""
    best: dict[str, Any] | None = None
    for record in records:
        if best is None or record["value"] > best["value"]:
            best = record
    return best


@contextmanager
def training_state_kept(model: torch.nn.Module) -> Iterator[None]:
    """Restore the global RNGs, every module's train/eval mode and `requires_grad` on exit,
    so what runs inside cannot change the training that follows."""
    modules = list(model.modules())
    tokenizer = getattr(model, "tokenizer", None)  # held beside the model, not a submodule
    if isinstance(tokenizer, torch.nn.Module):
        modules += list(tokenizer.modules())
    modes = [(m, m.training) for m in modules]
    grads = [(p, p.requires_grad) for m in modules for p in m.parameters(recurse=False)]
    cpu_rng = torch.get_rng_state()
    cuda_rng = torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else None
    numpy_rng = np.random.get_state()
    python_rng = random.getstate()
    try:
        yield
    finally:
        torch.set_rng_state(cpu_rng)
        if cuda_rng is not None:
            torch.cuda.set_rng_state_all(cuda_rng)
        np.random.set_state(numpy_rng)
        random.setstate(python_rng)
        for module, training in modes:
            module.training = training
        for param, requires_grad in grads:
            param.requires_grad_(requires_grad)


class PeriodicEvaluation:
    """The loop hook of `--eval-every`: evaluates, records and keeps the best policy.

    With `eval_every` 0 it evaluates nothing but still keeps `evals.jsonl` and `best/` in
    step with the training: cleared by a fresh run, trimmed by a resumed one.
    """

    def __init__(
        self,
        run: Path,
        model: VQBeT,
        *,
        env: str | None,
        train: TrainConfig,
        sampling: SamplingConfig,
        device: str,
        save_best: SaveBest,
        goals: Sequence[CommandedGoal] | None = None,
    ) -> None:
        from vqbet_cli.artifacts.runs import POLICY
        from vqbet_cli.envs.registry import get_spec
        from vqbet_cli.evaluate.goals import goal_metric

        self.run, self.model, self.train = Path(run), model, train
        self.env = evaluation_env(env) if train.eval_every > 0 else env
        # A goal-conditioned run's evaluations command these goals, ranked by their score.
        self.goals = tuple(goals) if goals is not None else None
        self.metric = None
        if train.eval_every > 0:
            spec = get_spec(self.env)
            self.metric = goal_metric(self.env) if self.goals else spec.main_metric
        self.sampling, self.device, self.save_best = sampling, device, save_best
        self.folder = self.run / POLICY
        self.path = self.folder / EVALS_FILE
        self.best_dir = self.folder / BEST
        self.records: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None

    # ----- the loop's hook --------------------------------------------------------------
    def start(self, step: int) -> None:
        """A fresh run forgets earlier evaluations; a resumed one takes them up to `step`."""
        if step == 0:
            self.path.unlink(missing_ok=True)
            shutil.rmtree(self.best_dir, ignore_errors=True)
            self.records, self.best = [], None
            return
        trim_log(self.path, step)
        self.records = read_log(self.path)
        self.best = best_record(self.records)
        self._match_best_dir()
        # An interruption during the evaluation of the resumed step left it unrecorded.
        if is_eval_step(step, self.train) and all(r["step"] != step for r in self.records):
            self.evaluate(step)

    def after_step(self, step: int) -> None:
        if is_eval_step(step, self.train):
            self.evaluate(step)

    # ----- evaluating -------------------------------------------------------------------
    def evaluate(self, step: int) -> dict[str, Any]:
        """Run the policy of `step` from the run's evaluation seeds; record it, keep if best."""
        from vqbet_cli.console import err

        assert self.env is not None and self.metric is not None
        seeds = eval_seeds(self.train)
        # Nothing is written, read or timed beyond the rollouts: the summary alone counts.
        options = EvalOptions(len(seeds), seeds[0], goals=self.goals)
        began = time.perf_counter()
        with training_state_kept(self.model):
            info = {"env": self.env, "checkpoint": step, "path": f"{self.run}@step{step}"}
            # float64, as before float32 became the default: a resumed run's evaluations
            # are comparable with the ones it made before, and none depends on the batch.
            policy = Policy(
                self.model, info, replace(self.sampling), self.device, dtype=TRAINING_EVAL_DTYPE
            )
            summary = evaluate_policy(policy, self.env, options).summary
            record = eval_record(step, summary, self.metric)
            if self.best is None or record["value"] > self.best["value"]:
                # best/ first: a record never names a best that was not written.
                self.save_best(self.model, step, record)
                self.best = record
        self.records.append(record)
        atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in self.records))
        success = record["success_rate"]
        err.print(
            f"eval step {step}/{self.train.steps}: {self.metric} {record['value']:.3f}"
            f" (best {self.best['value']:.3f} at step {self.best['step']}),"
            f" success {success if success is not None else float('nan'):.2f},"
            f" {len(seeds)} episodes in {time.perf_counter() - began:.1f} s",
            highlight=False,
        )
        return record

    def _match_best_dir(self) -> None:
        # best/ may be from a step after the resumed one (a run killed between writing it
        # and recording it): rewrite it from the recorded best's checkpoint, or start over.
        if self.best is None:
            shutil.rmtree(self.best_dir, ignore_errors=True)
            return
        if best_step(self.best_dir) == self.best["step"]:
            return
        from vqbet_cli.artifacts.policy import load_checkpoint_model

        try:
            model, _ = load_checkpoint_model(self.run, self.best["step"])
        except ArtifactError:
            shutil.rmtree(self.best_dir, ignore_errors=True)
            self.best = None
            return
        self.save_best(model, self.best["step"], self.best)

    def summary(self) -> dict[str, Any] | None:
        """What metrics.json and last_train.json say about the evaluations, if there were any."""
        if self.best is None:
            return None
        return {
            "metric": self.best["metric"],
            "best_step": self.best["step"],
            "best_value": self.best["value"],
            "evaluations": len(self.records),
        }
