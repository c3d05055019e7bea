"""One check for every method: a policy acts the same through its traced graph as through
its eager modules, while its batch shrinks as episodes end."""

from __future__ import annotations

import numpy as np
import torch

from vqbet_cli.models.policy import Policy, SamplingConfig


def graph_and_eager_actions(model: torch.nn.Module, obs_dim: int, scale: float = 1.0) -> None:
    """Acts 4 rows for 4 steps, then rows 3 and 1 for 4 more, with `fast` on and off;
    asserts the graph was built (and used) and that the actions agree to float32 rounding."""
    actions = {}
    for fast in (True, False):
        policy = Policy(model, {}, SamplingConfig(temperature=1.0, seed=4), fast=fast)
        policy.reset(4)
        rng = np.random.default_rng(0)
        steps = [policy.act_batch(scale * rng.normal(size=(4, obs_dim))) for _ in range(4)]
        policy.keep_rows([3, 1])
        steps += [policy.act_batch(scale * rng.normal(size=(2, obs_dim))) for _ in range(4)]
        assert bool(policy._traced) is fast
        actions[fast] = np.concatenate([s.ravel() for s in steps])
    np.testing.assert_allclose(actions[True], actions[False], rtol=1e-5, atol=1e-6)
