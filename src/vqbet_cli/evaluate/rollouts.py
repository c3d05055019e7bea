"""Closed-loop rollouts of a policy in a registered environment.

All episodes of an evaluation run side by side: the policy is called once per control
step for every environment still running (`act_batch`); finished ones drop out.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from vqbet_cli import observations
from vqbet_cli.envs.registry import make_env
from vqbet_cli.errors import UsageError
from vqbet_cli.evaluate.envgroup import EnvGroup, StepResult, scalar_info
from vqbet_cli.models.policy import Policy
from vqbet_cli.stats import latency_summary, proportion_interval

if TYPE_CHECKING:
    from vqbet_cli.evaluate.goals import CommandedGoal

Progress = Callable[[int, int], None]
# What `record=True` keeps of every step; `record` may also name a subset of these.
RECORDED = frozenset({"obs", "actions", "states", "codes", "scores", "rewards"})


@dataclass
class Episode:
    seed: int
    steps: int = 0
    success: bool = False
    final_info: dict[str, Any] = field(default_factory=dict)  # the last step's scalar info
    peak: dict[str, float] = field(default_factory=dict)  # running max of numeric info
    # The per-step lists below fill only with `record` (frames: with `render_size`).
    obs: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)  # with render: reset's, then each step's
    codes: list[np.ndarray] = field(default_factory=list)  # with record: each action's codes
    scores: list[float] = field(default_factory=list)  # with record: each step's env score

    def record_info(self, info: dict[str, Any]) -> None:
        self.final_info = scalar_info(info)
        for key, value in self.final_info.items():
            if isinstance(value, float):
                self.peak[key] = max(self.peak.get(key, value), value)
        self.success = self.success or bool(info.get("is_success", False))

    def summary(self) -> dict[str, Any]:
        """JSON-ready: seed, steps, success and the final scalar info."""
        return {"seed": self.seed, "steps": self.steps, "success": self.success, **self.final_info}


@dataclass
class Timing:
    """Where an evaluation's time went (seconds): in the policy, and stepping environments."""

    policy_s: float = 0.0
    env_s: float = 0.0


def run_episodes(
    policy: Policy,
    env_name: str,
    seeds: list[int],
    *,
    record: bool | Collection[str] = False,
    render_size: int | None = None,
    batch_size: int | None = None,
    workers: int = 1,
    progress: Progress | None = None,
    timing: Timing | None = None,
    goals: Sequence[CommandedGoal] | None = None,
) -> list[Episode]:
    """One episode per seed, `batch_size` environments at a time over `workers` processes
    (default: as many as fit in memory, `default_batch_size`); each batch's environments
    are closed before the next batch's are made. `record=True` keeps every step's
    observation, action, state, codes, score and reward; a collection of RECORDED names
    keeps only those. With `render_size`, each episode keeps its frames. A goal-conditioned
    policy takes `goals`, one per seed (evaluate/goals.py): episode i is commanded goals[i].

    Each episode's sampling stream is keyed by its seed, so the episodes' results do not
    depend on `batch_size` or `workers`: batch_size 1 is plain sequential evaluation."""
    from vqbet_cli.evaluate.budget import default_batch_size

    check_goals(policy, env_name, seeds, goals)

    if batch_size is None:
        batch_size = default_batch_size(env_name, len(seeds))
    if batch_size < 1 or workers < 1:
        raise UsageError("batch size and workers must be >= 1")
    if seeds and min(seeds) < 0:
        # Caught here so library callers get the same line as the CLI, not gymnasium's error.
        raise UsageError(f"episode seeds must be >= 0 (got {min(seeds)})")
    kept = recorded_fields(record)
    timing = timing if timing is not None else Timing()
    results: list[Episode] = []
    for begin in range(0, len(seeds), batch_size):
        batch = seeds[begin : begin + batch_size]

        def report(done_in_batch: int, before: int = len(results)) -> None:
            if progress:
                progress(before + done_in_batch, len(seeds))

        commanded = None if goals is None else goals[begin : begin + batch_size]
        results += _run_batch(
            policy, env_name, batch, kept, render_size, workers, timing, report, commanded
        )
    return results


def check_goals(
    policy: Policy, env_name: str, seeds: Sequence[int], goals: Sequence[CommandedGoal] | None
) -> None:
    """Goals where the policy is goal-conditioned and none where it is not, one per seed;
    one clear line otherwise."""
    if policy.goal_window and goals is None:
        raise UsageError(
            f"the policy is goal-conditioned (a goal of {policy.goal_window} observations):"
            " command its goals (vqbet eval --goals random, or --goals FILE)"
        )
    if goals is None:
        return
    if not policy.goal_window:
        raise UsageError("the policy is not goal-conditioned: it takes no goals")
    from vqbet_cli.evaluate.goals import goal_task

    goal_task(env_name)  # the environment takes goals
    if [goal.seed for goal in goals] != list(seeds):
        raise UsageError("commanded goals must name the episode seeds, one each, in order")


def recorded_fields(record: bool | Collection[str]) -> frozenset[str]:
    """The per-step lists `run_episodes` fills for this `record` argument."""
    if isinstance(record, bool):
        return RECORDED if record else frozenset()
    fields = frozenset(record)
    if not fields <= RECORDED:
        raise UsageError(f"cannot record {sorted(fields - RECORDED)}; known: {sorted(RECORDED)}")
    return fields


def _run_batch(
    policy: Policy,
    env_name: str,
    seeds: list[int],
    kept: frozenset[str],
    render_size: int | None,
    workers: int,
    timing: Timing,
    report: Callable[[int], None],
    goals: Sequence[CommandedGoal] | None = None,
) -> list[Episode]:
    from vqbet_cli.envs.registry import get_spec

    spec = get_spec(env_name)
    score_key = spec.score
    episodes = [Episode(seed) for seed in seeds]
    options = None
    if goals is not None and spec.goals is not None:
        options = [spec.goals.reset_options(goal.command) for goal in goals]
    with EnvGroup(env_name, len(seeds), workers=workers, render_size=render_size) as envs:
        start = time.perf_counter()
        obs, frames = envs.reset(seeds, options)
        timing.env_s += time.perf_counter() - start
        for episode, frame in zip(episodes, frames, strict=True):
            if frame is not None:
                episode.frames.append(frame)
        policy.reset(len(seeds), keys=seeds)
        if goals is not None:
            window = policy.goal_window
            given = [
                goal.goal_window(spec.goals, observations.row(obs, k), window)
                for k, goal in enumerate(goals)
            ]
            policy.set_goals(np.stack(given))
        active = list(range(len(seeds)))  # rows of `episodes` still running, in policy order
        while active:
            start = time.perf_counter()
            actions = policy.act_batch(obs)
            codes = policy.last_codes
            timing.policy_s += time.perf_counter() - start
            start = time.perf_counter()
            steps = envs.step(active, actions, record="states" in kept)
            timing.env_s += time.perf_counter() - start
            keep: list[int] = []
            for k, (row, result) in enumerate(zip(active, steps, strict=True)):
                episode = episodes[row]
                step_codes = None if codes is None else codes[k]
                _record_step(episode, kept, obs, k, actions[k], step_codes, result, score_key)
                if result.frame is not None:
                    episode.frames.append(result.frame)
                episode.steps += 1
                episode.record_info(result.info)
                observations.set_row(obs, k, result.obs)
                if not (result.terminated or result.truncated):
                    keep.append(k)
            if len(keep) < len(active):
                # Finished episodes drop out of the batch, in the envs and in the policy.
                active = [active[k] for k in keep]
                obs = observations.take(obs, keep)
                report(len(seeds) - len(active))
                if active:
                    policy.keep_rows(keep)
    return episodes


def _record_step(
    episode: Episode,
    kept: frozenset[str],
    obs: observations.Batch,
    k: int,
    action: np.ndarray,
    codes: np.ndarray | None,
    result: StepResult,
    score_key: str,
) -> None:
    """Append what `kept` names of one step (row `k` of the batch) to the episode's lists."""
    if "obs" in kept:
        episode.obs.append(observations.row(obs, k))
    if "actions" in kept:
        episode.actions.append(action.copy())
    if "codes" in kept and codes is not None:
        episode.codes.append(codes.copy())
    if "states" in kept and result.state is not None:
        episode.states.append(result.state)
    if "scores" in kept:
        episode.scores.append(float(result.info.get(score_key, 0.0)))
    if "rewards" in kept:
        episode.rewards.append(result.reward)


def measure_latency(
    policy: Policy,
    env_name: str,
    seed: int,
    steps: int = 200,
    warmup: int = 20,
    goal: CommandedGoal | None = None,
) -> dict[str, float]:
    """Per-step time of `act()` on one environment, after warm-up (commanded `goal`, for a
    goal-conditioned policy)."""
    from vqbet_cli.envs.registry import get_spec

    env = make_env(env_name)
    task = get_spec(env_name).goals
    options = task.reset_options(goal.command) if goal is not None and task else None

    def new_episode() -> Any:
        obs, _ = env.reset(seed=seed, options=options)
        policy.reset(1)
        if goal is not None:
            policy.set_goals(goal.goal_window(task, obs, policy.goal_window)[None])
        return obs

    try:
        obs = new_episode()
        times = []
        for step in range(steps + warmup):
            start = time.perf_counter()
            action = policy.act(obs)
            elapsed = time.perf_counter() - start
            if step >= warmup:
                times.append(elapsed)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs = new_episode()
    finally:
        env.close()
    return latency_summary(times)


def episode_outcomes(env_name: str, episodes: list[Episode]) -> list[str | None]:
    """Each episode's outcome label (None: not completed, or the env labels none)."""
    from vqbet_cli.envs.registry import get_spec

    spec = get_spec(env_name)
    if spec.outcome is None:
        return [None] * len(episodes)
    label_of = spec.outcome
    return [label_of(e.final_info) for e in episodes]


def summarise(
    env_name: str,
    seeds: list[int],
    episodes: list[Episode],
    data_labels: list[str | None] | None = None,
) -> dict[str, Any]:
    """The evaluation's metrics, JSON-ready: the common ones, the outcome distribution (and
    the data's, when its labels are given), then the environment's own."""
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.evaluate.outcomes import matched_entropy_bits, outcome_summary

    metrics: dict[str, Any] = {
        "env": env_name,
        "episodes": len(episodes),
        "seed0": seeds[0] if seeds else None,
        "success_rate": proportion_interval(sum(e.success for e in episodes), len(episodes)),
        "mean_steps": float(np.mean([e.steps for e in episodes])) if episodes else 0.0,
    }
    outcomes = outcome_summary(episode_outcomes(env_name, episodes))
    metrics["outcomes"] = outcomes["counts"]
    metrics["entropy_bits"] = outcomes["entropy_bits"]
    if data_labels is not None:
        data = outcome_summary(data_labels)
        metrics["data_outcomes"] = data["counts"]
        metrics["data_entropy_bits"] = data["entropy_bits"]
        # The data's entropy at the policy's number of completed rollouts (a fair match).
        metrics["data_entropy_bits_matched"] = matched_entropy_bits(
            data_labels, outcomes["completed"]
        )
    spec = get_spec(env_name)
    if spec.metrics is not None:
        metrics.update(spec.metrics(episodes))
    return metrics
