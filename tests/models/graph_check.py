"""One run for every method: a policy's actions through its traced graph and through its
eager modules, while its batch shrinks as episodes end."""

from __future__ import annotations

import numpy as np
import torch

from vqbet_cli.models.policy import Policy, SamplingConfig


def graph_and_eager_actions(
    model: torch.nn.Module, obs_dim: int, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Acts 4 rows for 4 steps, then rows 3 and 1 for 4 more, with `fast` on and off, on
    the same observations: (actions through the graph, eager actions, whether the fast
    policy built its graph and the eager one did not)."""
    actions, built = {}, []
    for fast in (True, False):
        policy = Policy(model, {}, SamplingConfig(temperature=1.0, seed=4), fast=fast)
        policy.reset(4)
        rng = np.random.default_rng(0)
        steps = [policy.act_batch(scale * rng.normal(size=(4, obs_dim))) for _ in range(4)]
        policy.keep_rows([3, 1])
        steps += [policy.act_batch(scale * rng.normal(size=(2, obs_dim))) for _ in range(4)]
        built.append((policy.compiled_graph is not None) is fast)
        actions[fast] = np.concatenate([s.ravel() for s in steps])
    return actions[True], actions[False], all(built)
