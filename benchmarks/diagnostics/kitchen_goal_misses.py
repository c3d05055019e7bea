"""Where a commanded Kitchen evaluation lost its tasks: how far each episode got through its
commanded sequence, what ended it, and which commanded task was missed for which.

    python benchmarks/diagnostics/kitchen_goal_misses.py EVAL_FOLDER [EVAL_FOLDER ...]

Reads each evaluation's `metrics.json` (per episode: the commanded tasks, the tasks done in
order, the steps) as `vqbet eval --goals` writes it, and prints one JSON object per folder:
episodes by commanded tasks done in order; of those that stopped short, how many did
another task instead (the environment ends an episode at its fourth task) and how many ran
out of steps; the commanded task missed and the task done in its place, most common first;
and how often each task was commanded at each position.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

from vqbet_cli.envs.kitchen.env import N_TASKS, TASKS


def tally(folder: Path) -> dict[str, object]:
    episodes = json.loads((folder / "metrics.json").read_text())["per_episode"]
    reached: Counter[int] = Counter()
    ended: Counter[str] = Counter()
    swaps: Counter[str] = Counter()
    commanded_at: list[Counter[str]] = [Counter() for _ in range(N_TASKS)]
    for episode in episodes:
        commanded, done, ordered = (
            episode["commanded"],
            episode["completed"],
            episode["commanded_done"],
        )
        reached[ordered] += 1
        for position, task in enumerate(commanded):
            commanded_at[position][TASKS[task]] += 1
        if ordered == N_TASKS:
            continue
        # The task done where the next commanded one was due, if any.
        instead = [t for t in done if t not in commanded[:ordered]]
        if instead:
            ended[f"after {ordered} in order: another task"] += 1
            swaps[f"{TASKS[commanded[ordered]]} -> {TASKS[instead[0]]}"] += 1
        else:
            ended[f"after {ordered} in order: out of steps"] += 1
    return {
        "folder": str(folder),
        "episodes": len(episodes),
        "commanded_done": {str(k): reached[k] for k in sorted(reached)},
        "stopped_short": dict(sorted(ended.items())),
        "missed_for": dict(swaps.most_common()),
        "commanded_at_position": [dict(c.most_common()) for c in commanded_at],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    for folder in parser.parse_args().folders:
        print(json.dumps(tally(folder)))


if __name__ == "__main__":
    main()
