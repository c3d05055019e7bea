"""Training logs (JSONL, one record per logged step), read safely after a kill."""

from __future__ import annotations

import json
from pathlib import Path

from vqbet_cli.artifacts.files import atomic_write_text
from vqbet_cli.errors import ArtifactError

# The fields of a log line the loop adds beside the step function's metrics.
LOG_FIELDS = ("step", "lr", "samples_per_s", "elapsed_s")


def log_lines(log_path: Path) -> list[tuple[str, dict]]:
    """The lines of a JSONL log with their records, in order (none when it does not exist).

    A last line that does not parse is one a kill cut off as it was written: it is left
    out. A bad line anywhere else is damage, refused."""
    if not Path(log_path).exists():
        return []
    # Bytes, not text: a cut-off line may end inside a multi-byte character.
    lines = [
        line
        for line in Path(log_path).read_bytes().decode("utf-8", errors="replace").splitlines()
        if line.strip()
    ]
    parsed = []
    for number, line in enumerate(lines, 1):
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):
                break
            raise ArtifactError(f"{log_path}: line {number} is not JSON (a damaged log)") from None
        if not isinstance(record, dict) or not isinstance(record.get("step"), int):
            raise ArtifactError(f"{log_path}: line {number} has no training step")
        parsed.append((line, record))
    return parsed


def read_log(log_path: Path) -> list[dict]:
    """The records of a JSONL training log, a cut-off last line left out."""
    return [record for _, record in log_lines(log_path)]


def trim_log(log_path: Path, step: int) -> None:
    """Drop the lines of a JSONL log whose "step" is after `step`, and a cut-off last line."""
    # A resumed run rewrites the steps after its checkpoint; drop their old lines.
    if not Path(log_path).exists():
        return
    kept = [line for line, record in log_lines(log_path) if record["step"] <= step]
    atomic_write_text(log_path, "".join(f"{line}\n" for line in kept))


def last_logged_metrics(log_path: Path) -> dict[str, float]:
    """The step function's metrics on the last line of a training log (none: empty)."""
    records = read_log(log_path)
    if not records:
        return {}
    return {k: v for k, v in records[-1].items() if k not in LOG_FIELDS}
