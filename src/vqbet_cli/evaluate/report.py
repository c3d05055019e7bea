"""An evaluation's report (report.md), and two evaluations compared side by side."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vqbet_cli.artifacts.files import atomic_write_text, read_json, sha256_file
from vqbet_cli.errors import ArtifactError
from vqbet_cli.stats import metric_mean

REPORT = "report.md"
METRICS = "metrics.json"


def metric_rows(metrics: Mapping[str, Any]) -> list[tuple[str, float, str]]:
    """(name, value, interval text) for every scalar result: means with their 95% interval,
    plain numbers as they are. Bookkeeping (seeds, sizes, timings) is left out."""
    skipped = {"episodes", "seed0", "batch", "workers"}
    rows: list[tuple[str, float, str]] = []
    for key, value in metrics.items():
        if key in skipped:
            continue
        mean = metric_mean(value)
        if mean is None:
            continue
        interval = ""
        if isinstance(value, Mapping) and "ci95_low" in value:
            interval = f"{value['ci95_low']:.3f} .. {value['ci95_high']:.3f}"
        rows.append((key, mean, interval))
    return rows


def _task_lines(metrics: Mapping[str, Any]) -> list[str]:
    """Per-task completions (Kitchen), where the environment reports them."""
    done = metrics.get("task_counts")
    if not isinstance(done, Mapping):
        return []
    first = metrics.get("first_task_counts", {}) or {}
    lines = ["## Tasks", "", "| task | episodes completing it | done first |", "|---|---|---|"]
    lines += [f"| {task} | {count} | {first.get(task, 0)} |" for task, count in done.items()]
    return lines + [""]


def write_report(
    folder: Path,
    metrics: Mapping[str, Any],
    command: str,
    version: str,
    hashes: Mapping[str, str | None],
    plots: Sequence[Path],
) -> Path:
    """report.md in `folder`: the metric table, the outcome distributions, the plots, the
    command that made it, the package version and the sha256 of every artefact involved."""
    lines = [
        f"# Evaluation: {metrics.get('env')}, {metrics.get('episodes')} episodes"
        f" from seed {metrics.get('seed0')}",
        "",
        f"Command: `{command}`",
        "",
        f"vqbet {version}; policy `{metrics.get('policy')}`",
        "",
        "| metric | value | 95% interval |",
        "|---|---|---|",
    ]
    lines += [
        f"| {name} | {value:.4g} | {interval} |" for name, value, interval in metric_rows(metrics)
    ]
    lines += ["", "## Outcomes", "", "| outcome | policy | data |", "|---|---|---|"]
    policy_counts = metrics.get("outcomes", {}) or {}
    data_counts = metrics.get("data_outcomes", {}) or {}
    for label in sorted(set(policy_counts) | set(data_counts)):
        lines.append(f"| {label} | {policy_counts.get(label, 0)} | {data_counts.get(label, '-')} |")
    data_entropy = metrics.get("data_entropy_bits")
    lines += [
        "",
        f"Outcome entropy: policy {metrics.get('entropy_bits', 0.0):.3f} bits"
        + (f", data {data_entropy:.3f} bits" if data_entropy is not None else ", data not read")
        + _matched_note(metrics.get("data_entropy_bits_matched")),
        "",
    ]
    lines += _task_lines(metrics)
    if plots:
        lines += ["## Plots", ""]
        lines += [f"![{plot.stem}]({plot.name})" for plot in plots]
        lines.append("")
    lines += ["## Artefacts (sha256)", "", "| artefact | sha256 |", "|---|---|"]
    lines += [f"| {name} | {digest or 'n/a'} |" for name, digest in hashes.items()]
    lines += [f"| {plot.name} | {sha256_file(plot)} |" for plot in plots]
    path = folder / REPORT
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path


def read_metrics(path: Path) -> dict[str, Any]:
    """An evaluation's metrics.json, given the file or its eval folder."""
    file = path / METRICS if path.is_dir() else path
    if not file.is_file():
        raise ArtifactError(f"{path}: no evaluation there (no {METRICS})")
    data = read_json(file, "not a readable metrics file")
    if not isinstance(data, dict) or "env" not in data:
        raise ArtifactError(f"{file}: not an evaluation's metrics")
    return data


def compare_rows(
    a: Mapping[str, Any], b: Mapping[str, Any]
) -> list[tuple[str, float | None, float | None, float | None]]:
    """(metric, value in A, value in B, B - A) over the scalar results of either."""
    left = {name: value for name, value, _ in metric_rows(a)}
    right = {name: value for name, value, _ in metric_rows(b)}
    rows = []
    for name in list(left) + [n for n in right if n not in left]:
        va, vb = left.get(name), right.get(name)
        diff = vb - va if va is not None and vb is not None else None
        rows.append((name, va, vb, diff))
    return rows


def _matched_note(matched: float | None) -> str:
    if matched is None:
        return ""
    return f" ({matched:.3f} bits in subsets of the data as large as the policy's completions)"
