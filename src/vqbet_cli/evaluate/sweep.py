"""Every kept checkpoint of a run evaluated on the same seeds, ranked (`vqbet eval
--checkpoint all`), to choose one on seeds other than those results are reported on.

The checkpoints are the run's complete `policy/checkpoints/step_*`, and its `policy/best/`
(kept by `vqbet train --eval-every`) when that step's checkpoint is no longer kept: the
same weights are not evaluated twice. Each is evaluated by `evaluate_policy` as `vqbet eval
--checkpoint STEP` would be, its folder written alike.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vqbet_cli.evaluate.rollouts import Progress
from vqbet_cli.evaluate.run import EvalOptions, Note, evaluate_policy, find_data_side
from vqbet_cli.models.policy import DEFAULT_INFERENCE_BACKEND, DEFAULT_INFERENCE_DTYPE

# (index from 1, how many, the checkpoint) before each evaluation; returns its progress hook.
Announce = Callable[[int, int, "int | str"], "Progress | None"]


def kept_checkpoints(run: Path, since: int = 0) -> list[int | str]:
    """The checkpoints of `run` to compare: each kept step from `since` on, in order, then
    "best" when the step it holds (from `since` on) is not kept any more."""
    from vqbet_cli.artifacts.checkpoint import is_complete
    from vqbet_cli.artifacts.policy import BEST, best_step
    from vqbet_cli.artifacts.runs import POLICY

    folder = Path(run) / POLICY / "checkpoints"
    steps = sorted(
        int(p.name.split("_", 1)[1])
        for p in folder.glob("step_*")
        if p.is_dir() and p.name.split("_", 1)[1].isdigit() and is_complete(p)
    )
    steps = [step for step in steps if step >= since]
    chosen: list[int | str] = list(steps)
    best = best_step(Path(run) / POLICY / BEST)
    if best is not None and best >= since and best not in steps:
        chosen.append(BEST)
    return chosen


def sweep_checkpoints(
    run: Path,
    env: str | None,
    options: EvalOptions,
    *,
    sampling: dict[str, Any],
    device: str = "cpu",
    dtype: str = DEFAULT_INFERENCE_DTYPE,
    backend: str = DEFAULT_INFERENCE_BACKEND,
    announce: Announce | None = None,
    note: Note | None = None,
    since: int = 0,
    goals: Callable[[Any, str, EvalOptions], EvalOptions] | None = None,
) -> dict[str, Any]:
    """Evaluate every checkpoint of `kept_checkpoints(run)` with `options` (the same seeds
    for all); the rows ranked by the environment's main metric, highest first.

    `env`: the environment (default: the policy's); `since`: the first training step
    compared (a long run's late checkpoints only); `goals`: `(policy, env, options) ->
    options` commanding a goal-conditioned run's goals, called once; `sampling`: overrides
    of the run's recommended sampling (None values keep it). Returns {env, metric, episodes, seed0,
    checkpoints: rows, best_step, best_checkpoint, METRIC: the best value}; each row has
    the checkpoint, its training step, the metric's mean and 95% interval, the success
    rate, the seconds it took and the folder written (None without `options.out`)."""
    from vqbet_cli.artifacts.loader import default_sampling, load_policy
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.errors import ArtifactError, UsageError
    from vqbet_cli.stats import metric_mean

    checkpoints = kept_checkpoints(run, since)
    if not checkpoints:
        after = f" from step {since} on" if since else ""
        raise ArtifactError(f"{run}: keeps no policy checkpoint{after} to evaluate")
    chosen = default_sampling(Path(run), **sampling)
    rows: list[dict[str, Any]] = []
    data_side, metric, each = None, None, options
    for index, checkpoint in enumerate(checkpoints):
        start = time.perf_counter()
        policy = load_policy(run, device, chosen, checkpoint, dtype, backend)
        if env is None:
            env = policy.env
            if env is None:
                raise UsageError("the policy does not name its environment; pass --env")
        if metric is None:
            metric = get_spec(env).main_metric
            # The data is read once, for every checkpoint alike.
            if options.compare_data or options.data is not None:
                data_side = find_data_side(options.data, policy.info, env, note)
            each = dataclasses.replace(options, compare_data=False, data=None)
            if goals is not None:  # the same goals for every checkpoint, ranked by their score
                from vqbet_cli.evaluate.goals import goal_metric

                each = goals(policy, env, each)
                metric = goal_metric(env)
        progress = announce(index + 1, len(checkpoints), checkpoint) if announce else None
        result = evaluate_policy(
            policy,
            env,
            dataclasses.replace(each, checkpoint=checkpoint),
            progress=progress,
            data_side=data_side,
            note=note,
        )
        value = result.summary.get(metric)
        if metric_mean(value) is None:
            raise ArtifactError(f"the evaluation of {env} gave no metric '{metric}'")
        rows.append(
            {
                "checkpoint": checkpoint,
                "step": policy.info.get("step", checkpoint),
                metric: metric_mean(value),
                "ci95": (
                    [value["ci95_low"], value["ci95_high"]]
                    if isinstance(value, dict) and "ci95_low" in value
                    else None
                ),
                "success_rate": metric_mean(result.summary.get("success_rate")),
                "seconds": round(time.perf_counter() - start, 1),
                "eval": str(result.folder) if result.folder is not None else None,
            }
        )
    assert metric is not None and env is not None
    # Highest first; a tie keeps the earlier checkpoint first.
    ranked = sorted(rows, key=lambda row: -row[metric])
    best = ranked[0]
    return {
        "env": env,
        "metric": metric,
        "episodes": options.episodes,
        "seed0": options.seed,
        "checkpoints": ranked,
        "best_step": best["step"],
        "best_checkpoint": best["checkpoint"],
        metric: best[metric],
    }
