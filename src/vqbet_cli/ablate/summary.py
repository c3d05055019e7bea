"""An ablation's results over seeds: per variant the mean of each headline metric with its
95% interval over seeds (over the evaluation episodes when there is one seed), and the
paired difference to the base; as JSON, Markdown and a bar chart."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.ablate.variants import BASE
from vqbet_cli.artifacts.files import atomic_write_text
from vqbet_cli.stats import small_sample_interval

RESULTS_JSON, TABLE_MD, BARS_PNG = "results.json", "table.md", "bars.png"


def aggregate(arms: list[dict[str, Any]], variants: list[str]) -> dict[str, Any]:
    """{variant: {metric: {mean, ci95_low, ci95_high, n, per_seed, delta}}} from the arms'
    results. `delta` is the variant's value minus the base's, paired by seed.

    Over several seeds the interval is Student t over them. With one seed there is nothing
    to spread over, so the interval is the one the evaluation gave over its episodes
    (`interval_over` says which), and the difference to the base has none."""
    by_variant: dict[str, dict[int, dict[str, Any]]] = {v: {} for v in variants}
    for arm in arms:
        by_variant[arm["variant"]][arm["seed"]] = arm
    base = by_variant[BASE]
    metrics = list(arms[0]["metrics"]) if arms else []
    one_seed = all(len(rows) <= 1 for rows in by_variant.values())
    table: dict[str, Any] = {}
    for name in variants:
        rows = by_variant[name]
        seeds = sorted(rows)
        entry: dict[str, Any] = {"label": rows[seeds[0]]["label"] if seeds else name}
        for metric in metrics:
            values = [_number(rows[s]["metrics"].get(metric)) for s in seeds]
            stat = small_sample_interval(np.array(values))
            if one_seed and seeds:
                stat.update(_episode_interval(rows[seeds[0]], metric))
            stat["per_seed"] = dict(zip(map(str, seeds), values, strict=True))
            if name != BASE:
                paired = [s for s in seeds if s in base]
                diffs = [
                    _number(rows[s]["metrics"].get(metric))
                    - _number(base[s]["metrics"].get(metric))
                    for s in paired
                ]
                stat["delta"] = small_sample_interval(np.array(diffs))
            entry[metric] = stat
        table[name] = entry
    over = "episodes" if one_seed else "seeds"
    return {"metrics": metrics, "variants": table, "interval_over": over}


def ranking(summary: dict[str, Any]) -> list[str]:
    """The variants by the main metric's mean (the first metric), highest first; a variant
    without a value comes last, and ties keep the study's order."""
    if not summary["metrics"]:
        return list(summary["variants"])
    main = summary["metrics"][0]

    def key(name: str) -> float:
        mean = summary["variants"][name][main]["mean"]
        return -mean if math.isfinite(mean) else math.inf

    return sorted(summary["variants"], key=key)


def _episode_interval(arm: dict[str, Any], metric: str) -> dict[str, float]:
    """The 95% interval over episodes that the arm's evaluation reported for `metric`
    (none for a metric without one, such as entropy)."""
    reported = arm.get("summary", {}).get(metric)
    if not isinstance(reported, dict) or "ci95_low" not in reported:
        return {}
    return {"ci95_low": float(reported["ci95_low"]), "ci95_high": float(reported["ci95_high"])}


def _number(value: Any) -> float:
    return float("nan") if value is None else float(value)


def _cell(stat: dict[str, Any] | None, signed: bool = False, digits: int = 3) -> str:
    """ "mean (low .. high)", the interval left out where undefined; signed for differences."""
    if stat is None:
        return "—"
    mean, low, high = stat["mean"], stat["ci95_low"], stat["ci95_high"]
    if not math.isfinite(mean):
        return "n/a"
    form = f"{'+' if signed else ''}.{digits}f"
    text = format(mean, form)
    if math.isfinite(low) and math.isfinite(high):
        text += f" ({format(low, form)} .. {format(high, form)})"
    return text


def table_rows(summary: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows: variant, then per metric its mean (interval), and for the main
    metric (the first) the difference to the base."""
    metrics = summary["metrics"]
    if not metrics:
        return ["variant"], []
    main = metrics[0]
    over = summary["interval_over"]
    header = ["variant", f"{main} (95% CI over {over})", f"Δ {main} vs base", *metrics[1:]]
    rows = []
    for name, entry in summary["variants"].items():
        rows.append(
            [
                entry["label"],
                _cell(entry[main]),
                _cell(entry[main].get("delta"), signed=True) if name != BASE else "—",
                *(_cell(entry[m]) for m in metrics[1:]),
            ]
        )
    return header, rows


def write_outputs(
    folder: Path,
    plan: dict[str, Any],
    summary: dict[str, Any],
    arms: list[dict[str, Any]],
    command: str = "",
    title: str = "Ablation of",
) -> list[Path]:
    """results.json, table.md (headed "`title` BASE") and bars.png in `folder`; the paths
    written."""
    from vqbet_cli.evaluate.plots import write_interval_bars

    folder = Path(folder)
    results = {"plan": plan, "command": command, "summary": summary, "arms": arms}
    atomic_write_text(folder / RESULTS_JSON, json.dumps(results, indent=2) + "\n")
    header, rows = table_rows(summary)
    if summary["interval_over"] == "episodes":
        intervals = (
            "Intervals: over the evaluation episodes, as the evaluation reports them (one "
            "seed gives none over seeds); the difference to the base has none."
        )
    else:
        intervals = "Intervals: Student t over seeds; the difference to the base is paired by seed."
    lines = [
        f"# {title} {plan['base']}",
        "",
        f"{len(plan['seeds'])} training seed(s) ({', '.join(map(str, plan['seeds']))}) per "
        f"variant, {plan['steps']} policy training steps each, evaluated on the same "
        f"{plan['episodes']} episodes (environment seeds {plan['eval_seed']} .. "
        f"{plan['eval_seed'] + plan['episodes'] - 1}). {intervals}",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
    ]
    if command:
        lines += ["Command:", "", f"    {command}", ""]
    atomic_write_text(folder / TABLE_MD, "\n".join(lines))
    paths = [folder / RESULTS_JSON, folder / TABLE_MD]
    if summary["metrics"]:
        main = summary["metrics"][0]
        entries = list(summary["variants"].values())
        paths.append(
            write_interval_bars(
                folder / BARS_PNG,
                [e["label"] for e in entries],
                [e[main] for e in entries],
                main,
                f"{main} by variant (95% CI over {summary['interval_over']})",
            )
        )
    return paths
