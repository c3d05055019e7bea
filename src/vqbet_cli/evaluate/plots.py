"""Evaluation plots: the policy's episodes drawn over the scene, beside the data's, and scores.

Everything is drawn on bare `matplotlib.figure.Figure` objects rendered by the Agg canvas,
so no GUI backend is ever touched and pyplot's global state stays as the caller left it.
Images are small on purpose (about 400 px a panel) so they can be committed as docs.

Colours follow outcome labels: sorted labels take a fixed palette in order, and one
mapping is built per call so a label has the same colour in every image of that call. Too
many outcomes are first folded (`fold_rare_outcomes`) so that colours stay distinct.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vqbet_cli.artifacts.files import atomic_write_bytes
from vqbet_cli.envs.scene import scene_observations
from vqbet_cli.errors import NotAvailableError

if TYPE_CHECKING:
    from vqbet_cli.envs.spec import PlotScene

TRAJECTORIES_PNG = "trajectories.png"
DATA_VS_POLICY_PNG = "data_vs_policy.png"
SCORES_PNG = "scores.png"

# Colour-blind-friendly and distinct from the grey used for episodes that did not complete.
PALETTE = (
    "#0072b2",  # blue
    "#d55e00",  # vermillion
    "#009e73",  # green
    "#cc79a7",  # pink
    "#e69f00",  # orange
    "#56b4e9",  # sky blue
    "#7a3e9d",  # purple
    "#8c564b",  # brown
    "#f0e442",  # yellow
    "#000000",  # black
)
INCOMPLETE_COLOR = "#9a9a9a"
INCOMPLETE_LABEL = "incomplete"
# Beyond this many distinct outcomes (Kitchen's task orders run to hundreds) colours repeat and
# the legend outgrows the figure, so the rarer ones are drawn together as one.
MAX_OUTCOME_LABELS = len(PALETTE) - 1
OTHER_LABEL = "other outcomes"
OTHER_COLOR = "#bcbd22"  # olive: outside PALETTE and unlike the incomplete grey

DPI = 90
PANEL_INCHES = 4.5
FONT_SIZE = 8


@dataclass
class Trajectory:
    """One episode for plotting: its observations and its outcome label."""

    obs: np.ndarray  # (T, O) observations of one episode, in env units
    outcome: str | None  # the episode's outcome label; None = did not complete


def label_colors(labels: Iterable[str | None]) -> dict[str | None, str]:
    """A colour per label: sorted labels take PALETTE in order (cycling past its end);
    OTHER_LABEL is always OTHER_COLOR and None (did not complete) INCOMPLETE_COLOR."""
    names = sorted({label for label in labels if label is not None and label != OTHER_LABEL})
    colors: dict[str | None, str] = {
        name: PALETTE[i % len(PALETTE)] for i, name in enumerate(names)
    }
    colors[OTHER_LABEL] = OTHER_COLOR
    colors[None] = INCOMPLETE_COLOR
    return colors


ORDER_SEPARATOR = " > "  # outcome labels that are sequences (Kitchen's task orders)


def fold_rare_outcomes(
    groups: Sequence[Sequence[Trajectory]], keep: int = MAX_OUTCOME_LABELS
) -> list[list[Trajectory]]:
    """The same episodes, with at most `keep` outcome labels besides OTHER_LABEL and None.

    Too many sequence labels ("a > b > c") are first shortened to their first step ("a > ..."),
    which says most about the mode chosen; what is still too many keeps its `keep` most
    frequent labels (counted over every group, ties broken by name) and calls the rest
    OTHER_LABEL. Incomplete episodes stay None."""
    labels = {e.outcome for group in groups for e in group if e.outcome is not None}
    if len(labels) <= keep:
        return [list(group) for group in groups]
    if all(ORDER_SEPARATOR in label for label in labels):
        rename = {label: label.split(ORDER_SEPARATOR)[0] + " > ..." for label in labels}
    else:
        rename = {label: label for label in labels}
    counts: dict[str, int] = {}
    for group in groups:
        for episode in group:
            if episode.outcome is not None:
                name = rename[episode.outcome]
                counts[name] = counts.get(name, 0) + 1
    kept = set(sorted(counts, key=lambda name: (-counts[name], name))[:keep])
    for label, name in rename.items():
        rename[label] = name if name in kept else OTHER_LABEL
    return [
        [e if e.outcome is None else Trajectory(e.obs, rename[e.outcome]) for e in group]
        for group in groups
    ]


def write_eval_plots(
    env_name: str,
    policy: Sequence[Trajectory],
    data: Sequence[Trajectory] | None,
    scores: Sequence[float],
    score_name: str,
    folder: Path,
) -> list[Path]:
    """Write trajectories.png, data_vs_policy.png (when `data` has episodes) and scores.png
    into `folder`; return their paths in that order."""
    _require_matplotlib()
    folder = Path(folder)
    policy, data = fold_rare_outcomes([policy, list(data or [])])
    colors = label_colors([t.outcome for t in [*policy, *data]])
    paths = [folder / TRAJECTORIES_PNG]
    _save(_trajectories_figure(env_name, policy, colors), paths[-1])
    if data:
        paths.append(folder / DATA_VS_POLICY_PNG)
        _save(_comparison_figure(env_name, data, policy, colors), paths[-1])
    paths.append(folder / SCORES_PNG)
    _save(_scores_figure(env_name, scores, score_name), paths[-1])
    return paths


# ----- figures ------------------------------------------------------------------------------


def _require_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise NotAvailableError("evaluation plots need matplotlib: pip install matplotlib") from exc


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


def _save(fig: Any, path: Path) -> None:
    """Render through Agg into memory, then write the file atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    atomic_write_bytes(path, buffer.getvalue())


def _font_context() -> Any:
    import matplotlib

    return matplotlib.rc_context({"font.size": FONT_SIZE, "legend.fontsize": FONT_SIZE - 1})


def _trajectories_figure(
    env_name: str, episodes: Sequence[Trajectory], colors: dict[str | None, str]
) -> Any:
    with _font_context():
        fig = _figure(PANEL_INCHES, PANEL_INCHES + 0.5)
        ax = fig.add_subplot()
        title = _draw_scene(env_name, ax, episodes, colors)
        ax.set_title(f"{title}: policy, {len(episodes)} episodes")
        _legend(fig, colors, _counts(episodes), env_name)
    return fig


def _comparison_figure(
    env_name: str,
    data: Sequence[Trajectory],
    policy: Sequence[Trajectory],
    colors: dict[str | None, str],
) -> Any:
    with _font_context():
        fig = _figure(2 * PANEL_INCHES - 1.0, PANEL_INCHES)
        for ax, name, episodes in zip(
            fig.subplots(1, 2), ("data", "policy"), (data, policy), strict=True
        ):
            title = _draw_scene(env_name, ax, episodes, colors)
            ax.set_title(f"{title}: {name}, {len(episodes)} episodes")
        _legend(fig, colors, _counts([*data, *policy]), env_name, show_counts=False)
    return fig


def _scores_figure(env_name: str, scores: Sequence[float], score_name: str) -> Any:
    from matplotlib.ticker import MaxNLocator

    values = np.asarray(list(scores), dtype=np.float64).reshape(-1)
    values = values[np.isfinite(values)]
    with _font_context():
        fig = _figure(PANEL_INCHES, 3.0)
        ax = fig.add_subplot()
        if values.size:
            bins = int(min(30, max(5, math.ceil(math.sqrt(values.size)))))
            ax.hist(values, bins=bins, color=PALETTE[0], edgecolor="white", linewidth=0.5)
            mean = float(values.mean())
            ax.axvline(mean, color=PALETTE[1], linewidth=1.2, label=f"mean {mean:.3g}")
            ax.legend(loc="best")
        else:
            ax.text(0.5, 0.5, "no scores", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(score_name)
        ax.set_ylabel("episodes")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{env_name}: {score_name} over {values.size} episodes")
    return fig


def _counts(episodes: Sequence[Trajectory]) -> dict[str | None, int]:
    counts: dict[str | None, int] = {}
    for episode in episodes:
        counts[episode.outcome] = counts.get(episode.outcome, 0) + 1
    return counts


def _legend(
    fig: Any,
    colors: dict[str | None, str],
    counts: dict[str | None, int],
    env_name: str,
    show_counts: bool = True,
) -> None:
    """One legend below the panels: the labels present, in colour order, then line styles."""
    from matplotlib.lines import Line2D

    handles, names = [], []
    named = sorted(k for k in colors if k is not None and k != OTHER_LABEL)
    for label in [*named, OTHER_LABEL, None]:
        if label not in counts:
            continue
        name = INCOMPLETE_LABEL if label is None else label
        handles.append(Line2D([], [], color=colors[label], linewidth=2))
        names.append(f"{name} ({counts[label]})" if show_counts else name)
    scene = _scene(env_name)
    for line in scene.legend if scene is not None else ():
        handles.append(Line2D([], [], color="#444444", linewidth=line.width, linestyle=line.style))
        names.append(line.name)
    if handles:
        fig.legend(handles, names, loc="outside lower center", ncols=_legend_columns(fig, names))


def _legend_columns(fig: Any, names: Sequence[str]) -> int:
    """Up to 3 columns, as many as fit the figure's width at the legend's font size."""
    chars_per_inch = 72.0 / (0.6 * (FONT_SIZE - 1))  # an average glyph is ~0.6 em wide
    # Each entry also holds its line handle and padding, about 6 characters.
    per_entry = max(len(name) for name in names) + 6
    fitting = int(fig.get_figwidth() * chars_per_inch // per_entry)
    return max(1, min(3, len(names), fitting))


def _draw_scene(
    env_name: str, ax: Any, episodes: Sequence[Trajectory], colors: dict[str | None, str]
) -> str:
    """Draw the episodes over the env's scene on `ax`; return the panel's title stem."""
    scene = _scene(env_name)
    # Incomplete episodes go underneath so completed behaviour stays visible.
    ordered = sorted(episodes, key=lambda t: t.outcome is not None)
    # An episode with no observations has nothing to draw.
    ordered = [t for t in ordered if np.asarray(t.obs).size]
    if scene is None:
        return _draw_generic(env_name, ax, ordered, colors)
    return scene.draw(ax, ordered, colors)


def _scene(env_name: str) -> PlotScene | None:
    """The registered environment's own plot scene; None draws the generic one."""
    from vqbet_cli.envs.registry import ENVS

    spec = ENVS.get(env_name)
    return spec.scene if spec is not None else None


# ----- scenes -------------------------------------------------------------------------------


def _draw_generic(
    env_name: str, ax: Any, episodes: Sequence[Trajectory], colors: dict[str | None, str]
) -> str:
    """Any other environment: the first two observation dimensions (or the first over time)."""
    two_d = all(np.asarray(t.obs).ndim == 2 and np.asarray(t.obs).shape[1] >= 2 for t in episodes)
    for episode in episodes:
        obs = scene_observations(episode, 1, env_name)
        color = colors[episode.outcome]
        x, y = (obs[:, 0], obs[:, 1]) if two_d else (np.arange(len(obs)), obs[:, 0])
        ax.plot(x, y, color=color, linewidth=1.0, alpha=0.75)
        ax.plot(x[0], y[0], marker="o", markersize=3, color=color)
    ax.set_xlabel("obs[0]" if two_d else "step")
    ax.set_ylabel("obs[1]" if two_d else "obs[0]")
    return f"{env_name} (obs[0], obs[1])" if two_d else f"{env_name} (obs[0])"


def write_interval_bars(
    path: Path,
    labels: Sequence[str],
    intervals: Sequence[Mapping[str, float]],
    ylabel: str,
    title: str,
) -> Path:
    """A bar per label at its mean, with its 95% interval as an error bar (none where the
    interval is undefined, e.g. one seed); the first bar, the reference, in grey."""
    _require_matplotlib()
    means = [float(i["mean"]) for i in intervals]
    below = [
        m - i["ci95_low"] if math.isfinite(i["ci95_low"]) else 0.0
        for m, i in zip(means, intervals, strict=True)
    ]
    above = [
        i["ci95_high"] - m if math.isfinite(i["ci95_high"]) else 0.0
        for m, i in zip(means, intervals, strict=True)
    ]
    with _font_context():
        fig = _figure(max(3.0, 1.1 * len(labels) + 1.0), 3.2)
        ax = fig.add_subplot()
        colors = [INCOMPLETE_COLOR, *PALETTE[: max(0, len(labels) - 1)]]
        while len(colors) < len(labels):
            colors.append(PALETTE[len(colors) % len(PALETTE)])
        ax.bar(range(len(labels)), means, yerr=[below, above], color=colors, capsize=4)
        ax.set_xticks(range(len(labels)), labels, rotation=20, ha="right")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
        _save(fig, Path(path))
    return Path(path)
