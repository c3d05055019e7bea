"""How a commanded BlockPush evaluation failed: which blocks went where, per command.

    python benchmarks/diagnostics/blockpush_goal_misses.py EVAL_FOLDER [EVAL_FOLDER ...]

Reads each evaluation's `metrics.json` (its per-episode placements) and `goals.json` (the
command of each seed) as `vqbet eval --goals` writes them, and prints one JSON object per
folder: the episodes counted by (blocks placed, blocks placed where commanded, commanded
success), and the commanded success per command (assignment and the block placed last).
Episodes that placed blocks but not where commanded are goals misread, not pushes missed.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from pathlib import Path


def tally(folder: Path) -> dict[str, object]:
    metrics = json.loads((folder / "metrics.json").read_text())
    commands = {
        g["seed"]: g["command"] for g in json.loads((folder / "goals.json").read_text())["goals"]
    }
    outcomes: Counter[str] = Counter()
    by_command: dict[str, list[bool]] = defaultdict(list)
    for episode in metrics["per_episode"]:
        placed, right = episode["n_placed"], episode["commanded_placed"]
        outcomes[f"placed {placed}, {right} where commanded"] += 1
        command = commands[episode["seed"]]
        key = f"assignment {command['assignment']}, last {command.get('last', 1)}"
        by_command[key].append(bool(episode["commanded_success"]))
    return {
        "eval": str(folder),
        "episodes": len(metrics["per_episode"]),
        "outcomes": dict(sorted(outcomes.items())),
        "commanded_success_by_command": {
            key: {"episodes": len(v), "success": round(sum(v) / len(v), 3)}
            for key, v in sorted(by_command.items())
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    args = parser.parse_args()
    for folder in args.folders:
        print(json.dumps(tally(folder)))


if __name__ == "__main__":
    main()
