"""What the rest of the tool may ask of an environment: its `EnvSpec`.

Each environment is one package, `envs/<name>/`, whose `__init__.py` builds its spec from
its own modules. The spec holds callables, never import strings: the simulator and the
expert load only when called, so listing the registry stays cheap.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vqbet_cli.data.adapters import ImportAdapter
from vqbet_cli.data.sources import RemoteDataset

# A finished rollout's last info -> its outcome label (None: the behaviour did not complete).
Outcome = Callable[[Mapping[str, Any]], "str | None"]
# A stored episode's (arrays, meta) -> the same kind of label, for the data's distribution.
DataOutcome = Callable[[Mapping[str, Any], Mapping[str, Any]], "str | None"]


@dataclass(frozen=True)
class LegendLine:
    """A line style a plot scene draws, named in the plot's legend (e.g. "pusher")."""

    name: str
    width: float
    style: str = "-"


@dataclass(frozen=True)
class PlotScene:
    """How `vqbet eval` draws the environment under the episodes' paths.

    `draw(ax, episodes, colors)` draws on a matplotlib axes and returns the panel title;
    `episodes` are `evaluate.plots.Trajectory`, `colors` maps outcome labels to colours.
    `path_columns`: the observation columns `draw` reads at every step (of the first step it
    may read them all), so that a zoo model's packed data side keeps only those; None: all."""

    draw: Callable[[Any, Sequence[Any], Mapping[str | None, str]], str]
    legend: tuple[LegendLine, ...] = ()
    path_columns: tuple[int, ...] | None = None


def first_steps(conditions: Any, steps: int) -> Any:
    """A bool per step, true at the first step where each condition holds: `conditions`
    are bool arrays (steps,), one per sub-goal (a goal reached, a task done); a condition
    that never holds marks nothing. What a `GoalTask.subgoals` returns."""
    import numpy as np

    marked = np.zeros(steps, dtype=bool)
    for condition in conditions:
        if condition.any():
            marked[int(np.argmax(condition))] = True
    return marked


@dataclass(frozen=True)
class GoalTask:
    """How an environment is commanded a goal (goal-conditioned policies, docs/goals.md).

    A goal is drawn from an episode of the data: the policy is given that episode's last
    observations, and the environment the `command` the episode fulfilled, a JSON-able
    mapping whose keys the environment documents in `keys_help`."""

    # The stored keys and per-episode metadata `command` reads, besides the observations.
    keys: tuple[str, ...]
    # An episode's arrays {key: (T, ...)} and metadata {name: value} -> the command it
    # fulfilled, or None where it fulfilled none (such an episode gives no goal).
    command: Callable[[Mapping[str, Any], Mapping[str, Any]], dict[str, Any] | None]
    # A command -> the `reset(options=...)` entries that command it to the environment
    # (a ValueError for one that does not fit).
    reset_options: Callable[[Mapping[str, Any]], dict[str, Any]]
    keys_help: str
    meta_keys: tuple[str, ...] = ()
    # The metric that ranks goal-conditioned evaluations (None: the environment's own, when
    # that is already measured against the commanded goal).
    main_metric: str | None = None
    # Where the goal depends on the episode's scene (BlockPush's targets move): (first
    # observation (O,), command, window) -> the goal observations (window, O), built after
    # the reset instead of taken from the episode the command came from.
    scene_goal: Callable[[Any, Mapping[str, Any], int], Any] | None = None
    # An episode's observations (T, O) -> a bool per step, true where one of the
    # environment's named sub-goals is first reached (the `subgoal` hindsight source;
    # None: the environment names none).
    subgoals: Callable[[Any], Any] | None = None


@dataclass(frozen=True)
class EnvSpec:
    name: str
    # The environment's class (a gymnasium.Env), loaded on call: its module imports then.
    env_class: Callable[[], type]
    gym_id: str
    description: str
    # `make_expert(env, rng, noise)`, the scripted expert that `vqbet data collect` runs.
    expert: Callable[..., Any] | None = None
    # Finished evaluation episodes -> the environment's own metrics.
    metrics: Callable[[Sequence[Any]], dict[str, Any]] | None = None
    # Labels for rollouts and for stored episodes, comparable with each other.
    outcome: Outcome | None = None
    data_outcome: DataOutcome | None = None
    # `replay(store, progress=None) -> envs.replay.ReplayReport`: recorded actions replayed.
    replay: Callable[..., Any] | None = None
    scene: PlotScene | None = None
    # Where the environment's public demonstrations can be downloaded (`vqbet data download`).
    source: RemoteDataset | None = None
    # Import formats only this environment's data comes in (`vqbet data import --format`).
    importers: Mapping[str, Callable[..., Any]] = field(default_factory=dict)
    # How general formats (a Diffusion Policy buffer) yield this environment's observation.
    import_adapter: ImportAdapter | None = None
    # The key of `vqbet eval`'s metrics that ranks checkpoints (higher is better).
    main_metric: str = "success_rate"
    # The last info's key that scores one episode, for the score histogram of `vqbet eval`.
    score: str = "is_success"
    # The metrics a comparison of policies shows (`vqbet ablate`), the main one first.
    headline: tuple[str, ...] = ("success_rate",)
    # Resident memory of one more instance, in MB (benchmarks/performance/env_memory.py):
    # sizes `vqbet eval`'s default batch (evaluate/budget.py). None: not measured, not capped.
    memory_mb: float | None = None
    # Keyword arguments of the environment's class that make this entry (an observation
    # mode of a class another entry shares).
    options: Mapping[str, Any] = field(default_factory=dict)
    # The registered environment that serves this one's task with camera observations:
    # where policies trained on this environment's frames are evaluated.
    camera_env: str | None = None
    # For an environment observed through cameras: recorded states (T, S) -> the vectors
    # (T, O) its plot scene draws, so evaluations record states rather than frames.
    plot_states: Callable[[Any], Any] | None = None
    # How a goal is commanded to the environment (None: it takes no goals).
    goals: GoalTask | None = None

    def make(self, **kwargs: Any) -> Any:
        """A new instance of the environment."""
        return self.env_class()(**{**self.options, **kwargs})

    @property
    def fps(self) -> float | None:
        """The environment's control rate (its Gymnasium `render_fps`), for stored episodes."""
        return getattr(self.env_class(), "metadata", {}).get("render_fps")
