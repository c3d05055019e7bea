"""How many environments an evaluation steps side by side by default: what fits in memory.

Each registered environment states what one more instance costs (`EnvSpec.memory_mb`,
measured by benchmarks/performance/env_memory.py). The environments of one batch get at most
ENV_BUDGET_MB, or half of the memory the machine has available when that is less, so an
evaluation with the default batch takes about that plus the process itself (Python, torch,
the policy and the environment's libraries; measured in docs/memory.md). Batches are made
and closed one after the other, so the episode count does not add to it.
"""

from __future__ import annotations

import math
from pathlib import Path

from vqbet_cli.envs.registry import get_spec

# The fixed default before memory was counted (docs/results.md, "Batched evaluation").
MAX_BATCH = 50
# 2 GB of environments keeps an evaluation under 3 GB in all: a laptop's share.
ENV_BUDGET_MB = 2048.0
# Never plan on more than this share of the memory the machine has available now.
AVAILABLE_SHARE = 0.5
MEMINFO = Path("/proc/meminfo")


def available_memory_mb(meminfo: Path = MEMINFO) -> float | None:
    """MemAvailable from /proc/meminfo, in MB; None where there is no such file (not Linux)."""
    try:
        text = meminfo.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) / 1024
    return None


def env_budget_mb(available_mb: float | None = None) -> float:
    """The memory the environments of one batch may take, in MB."""
    available = available_memory_mb() if available_mb is None else available_mb
    if available is None:
        return ENV_BUDGET_MB
    return min(ENV_BUDGET_MB, AVAILABLE_SHARE * available)


def default_batch_size(env_name: str, episodes: int, budget_mb: float | None = None) -> int:
    """The default batch: at most MAX_BATCH environments and no more than fit in `budget_mb`
    (default: `env_budget_mb()`), at least 1; then evened out over the fewest batches that
    take every episode, so no last batch runs a few stragglers on its own."""
    cost = get_spec(env_name).memory_mb
    largest = MAX_BATCH
    if cost:
        budget = env_budget_mb() if budget_mb is None else budget_mb
        largest = min(largest, int(budget // cost))
    largest = max(1, largest)
    episodes = max(1, episodes)
    batches = math.ceil(episodes / largest)
    return math.ceil(episodes / batches)
