"""Closed-loop rollouts of a policy in a registered environment.

All episodes of an evaluation run side by side: the policy is called once per control
step for every environment still running (`act_batch`); finished ones drop out.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vqbet_cli.envs.registry import make_env
from vqbet_cli.evaluate.stats import latency_summary, proportion_interval
from vqbet_cli.models.policy import Policy

Progress = Callable[[int, int], None]


@dataclass
class Episode:
    seed: int
    steps: int = 0
    success: bool = False
    final_info: dict[str, Any] = field(default_factory=dict)  # the last step's scalar info
    peak: dict[str, float] = field(default_factory=dict)  # running max of numeric info
    obs: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)

    def record_info(self, info: dict[str, Any]) -> None:
        self.final_info = _scalars(info)
        for key, value in self.final_info.items():
            if isinstance(value, float):
                self.peak[key] = max(self.peak.get(key, value), value)
        self.success = self.success or bool(info.get("is_success", False))

    def summary(self) -> dict[str, Any]:
        """JSON-ready: seed, steps, success and the final scalar info."""
        return {"seed": self.seed, "steps": self.steps, "success": self.success, **self.final_info}


def _scalars(info: dict[str, Any]) -> dict[str, Any]:
    """The JSON-able part of an info dict: numbers, booleans and lists of ints."""
    kept: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, (bool, np.bool_)):
            kept[key] = bool(value)
        elif isinstance(value, (int, np.integer)):
            kept[key] = int(value)
        elif isinstance(value, (float, np.floating)):
            kept[key] = float(value)
        elif isinstance(value, (list, tuple)) and all(
            isinstance(v, (list, tuple)) and all(isinstance(x, (int, np.integer)) for x in v)
            for v in value
        ):
            kept[key] = [[int(x) for x in v] for v in value]
    return kept


def run_episodes(
    policy: Policy,
    env_name: str,
    seeds: list[int],
    *,
    record: bool = False,
    batch_size: int = 50,
    progress: Progress | None = None,
) -> list[Episode]:
    """One episode per seed, `batch_size` environments at a time."""
    results: list[Episode] = []
    for begin in range(0, len(seeds), batch_size):
        results += _run_batch(policy, env_name, seeds[begin : begin + batch_size], record)
        if progress:
            progress(len(results), len(seeds))
    return results


def _run_batch(policy: Policy, env_name: str, seeds: list[int], record: bool) -> list[Episode]:
    envs = [make_env(env_name) for _ in seeds]
    episodes = [Episode(seed) for seed in seeds]
    obs = np.stack([env.reset(seed=seed)[0] for env, seed in zip(envs, seeds, strict=True)])
    active = np.ones(len(envs), dtype=bool)
    policy.reset(len(envs))
    while active.any():
        actions = policy.act_batch(obs)
        for i in np.flatnonzero(active):
            episode, env = episodes[i], envs[i]
            if record:
                episode.obs.append(obs[i].copy())
                episode.actions.append(actions[i].copy())
                if hasattr(env, "get_state"):
                    episode.states.append(env.get_state())
            obs[i], reward, terminated, truncated, info = env.step(actions[i])
            episode.steps += 1
            episode.rewards.append(float(reward))
            episode.record_info(info)
            if terminated or truncated:
                active[i] = False
    return episodes


def measure_latency(
    policy: Policy, env_name: str, seed: int, steps: int = 200, warmup: int = 20
) -> dict[str, float]:
    """Per-step time of `act()` on one environment, after warm-up."""
    env = make_env(env_name)
    obs, _ = env.reset(seed=seed)
    policy.reset(1)
    times = []
    for step in range(steps + warmup):
        start = time.perf_counter()
        action = policy.act(obs)
        elapsed = time.perf_counter() - start
        if step >= warmup:
            times.append(elapsed)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset(seed=seed)
            policy.reset(1)
    return latency_summary(times)


def summarise(env_name: str, seeds: list[int], episodes: list[Episode]) -> dict[str, Any]:
    """The evaluation's metrics, JSON-ready: the common ones, then the environment's own."""
    from vqbet_cli.envs.registry import get_spec, resolve_target

    metrics: dict[str, Any] = {
        "env": env_name,
        "episodes": len(episodes),
        "seed0": seeds[0] if seeds else None,
        "success_rate": proportion_interval(sum(e.success for e in episodes), len(episodes)),
        "mean_steps": float(np.mean([e.steps for e in episodes])) if episodes else 0.0,
    }
    spec = get_spec(env_name)
    if spec.metrics is not None:
        metrics.update(resolve_target(spec.metrics)(episodes))
    return metrics
