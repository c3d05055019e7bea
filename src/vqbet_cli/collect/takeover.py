"""Episodes begun by a trained policy and finished by the scripted expert.

`vqbet data collect --takeover POLICY` runs the policy for a random number of steps, then
hands the scene to the expert (its `take_over(obs, info)`), and stores only the expert's
steps: demos that start where the policy's own mistakes lead, each with the expert's real,
executed actions (unlike relabelling, the stored action is always the one that was taken).
With several policies (the option repeated), each such episode draws one of them: data from
successive policies in one store, as DAgger aggregates its rounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vqbet_cli.errors import NotAvailableError, UsageError

_POLICIES: dict[str, Any] = {}  # per process: workers load the policy once


@dataclass(frozen=True)
class Takeover:
    policies: tuple[str, ...]  # run directories, policy folders or zoo names
    share: float = 0.5  # of the episodes that begin with a policy
    max_steps: int = 200  # the policy's steps are drawn uniformly from 1 .. max_steps

    def lead_in(self, seed: int) -> tuple[str | None, int]:
        """(the policy, its steps before the expert takes over) in episode `seed`;
        (None, 0) for an episode the expert does alone."""
        rng = np.random.default_rng([seed, 7])  # apart from the env's and expert's streams
        if rng.random() >= self.share:
            return None, 0
        steps = int(rng.integers(1, self.max_steps + 1))
        return self.policies[int(rng.integers(len(self.policies)))], steps


def check_takeover(takeover: Takeover, env_name: str) -> None:
    """Refuse bad settings, an expert that cannot take over, or a policy for another task."""
    from vqbet_cli.artifacts.loader import load_policy
    from vqbet_cli.collect.episodes import expert_factory
    from vqbet_cli.envs.registry import make_env

    if not takeover.policies:
        raise UsageError("--takeover needs at least one policy")
    if not 0.0 < takeover.share <= 1.0:
        raise UsageError("--takeover-share must be in (0, 1]")
    if takeover.max_steps < 1:
        raise UsageError("--takeover-max-steps must be >= 1")
    env = make_env(env_name)
    try:
        expert = expert_factory(env_name)(env, np.random.default_rng(0), 0.0)
        if not callable(getattr(expert, "take_over", None)):
            raise NotAvailableError(f"the expert of '{env_name}' cannot take over an episode")
        shapes = (env.observation_space.shape, env.action_space.shape)
    finally:
        env.close()
    # Loaded afresh for each collection (a run may have been retrained since the last
    # one) and kept: a one-process collection then runs these very policies.
    _POLICIES.clear()
    for name in takeover.policies:
        policy = _POLICIES[name] = load_policy(name)
        dims = ((policy.obs_dim,), (policy.action_dim,))
        if policy.env not in (None, env_name) or dims != shapes:
            raise UsageError(
                f"policy {name} is for {policy.env or 'another task'} "
                f"(observations {policy.obs_dim}, actions {policy.action_dim}), not {env_name}"
            )


def _policy(path: str) -> Any:
    if path not in _POLICIES:
        import multiprocessing as mp

        import torch

        from vqbet_cli.artifacts.loader import load_policy

        if mp.current_process().name != "MainProcess":
            torch.set_num_threads(1)  # one core per worker
        _POLICIES[path] = load_policy(path)
    return _POLICIES[path]


def run_lead_in(
    env: Any, obs: np.ndarray, info: dict[str, Any], name: str, seed: int, steps: int
) -> tuple[np.ndarray, dict[str, Any], bool]:
    """Step `env` with the policy `name` for `steps` steps from (obs, info); returns the
    last (obs, info) and whether the episode ended meanwhile. The policy samples from the
    stream named by `seed`, so a collection is reproducible."""
    policy = _policy(name)
    policy.reset(1, keys=[seed])
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        if terminated or truncated:
            return obs, info, True
    return obs, info, False
