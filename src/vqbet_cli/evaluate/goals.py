"""Commanded goals for evaluating goal-conditioned policies (`vqbet eval --goals`).

A goal is drawn from an episode of a store: the policy is given the episode's last g
observations (as `final` training goals are; a policy trained on `sequence` goals, its
sub-goal steps in order), and the environment the command that episode fulfilled (its
`EnvSpec.goals`, e.g. PushT's final block pose). Evaluation episode seed s always draws the
same episode, whatever the batch or the other seeds: every method evaluated on the same
seeds and data sees the same goals. A goal set is written as JSON beside the evaluation,
and a goals file in that form commands exactly those goals again.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.errors import DataError, UsageError

GOALS_FILE = "goals.json"  # beside an evaluation's metrics.json
GOALS_FORMAT = "vqbet-goals"
GOALS_VERSION = 1
# Mixed into each episode seed's generator, so goal draws are a stream of their own.
GOAL_STREAM = 7_001


@dataclass(frozen=True)
class CommandedGoal:
    """One evaluation episode's goal: what the policy is given and the environment told."""

    seed: int  # the evaluation episode's environment seed
    # (g, O) float32 in environment units; None where the environment builds them from the
    # episode's own scene at its reset (GoalTask.scene_goal: BlockPush).
    observations: np.ndarray | None
    command: dict[str, Any]  # the environment's reset options for it (EnvSpec.goals)
    source: dict[str, Any] = field(default_factory=dict)  # {"data", "episode"} when drawn

    def as_json(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "command": self.command,
            **({} if self.observations is None else {"observations": self.observations.tolist()}),
            **({"source": self.source} if self.source else {}),
        }

    def goal_window(self, task: Any, first: Any, window: int) -> np.ndarray:
        """The observations the policy is given, (window, O): this goal's own, or, where the
        goal depends on the scene, built from the episode's first observation `first`."""
        if self.observations is not None:
            return self.observations
        return np.asarray(task.scene_goal(first, self.command, window), dtype=np.float32)


def goal_task(env: str) -> Any:
    """The environment's GoalTask, or one clear refusal where it takes no goals."""
    from vqbet_cli.envs.registry import get_spec

    task = get_spec(env).goals
    if task is None:
        raise UsageError(f"{env} takes no commanded goals (environments that do: {_with_goals()})")
    return task


def _with_goals() -> str:
    from vqbet_cli.envs.registry import env_names, get_spec

    return ", ".join(name for name in env_names() if get_spec(name).goals is not None) or "none"


def goal_metric(env: str) -> str:
    """The metric that ranks evaluations with commanded goals in `env`."""
    from vqbet_cli.envs.registry import get_spec

    spec = get_spec(env)
    task = spec.goals
    return task.main_metric if task is not None and task.main_metric else spec.main_metric


def draw_goals(
    data: Path | str,
    env: str,
    window: int,
    seeds: Sequence[int],
    episodes: Sequence[int] | None = None,
    source: str = "final",
) -> list[CommandedGoal]:
    """One goal per evaluation seed, each from an episode of `data` (of `episodes`, default
    all) chosen by that seed alone; its observations built as the policy's training goals
    were (`source`: a `sequence` policy gets the episode's sub-goal steps in order, any
    other its last steps)."""
    from vqbet_cli.data.demonstrations import role_key
    from vqbet_cli.data.goals import commanded_observations, episode_commands
    from vqbet_cli.data.store import EpisodeStore

    task = goal_task(env)
    store = EpisodeStore.open(data)
    obs_key = role_key(store, "obs", "obs")
    pool = np.arange(store.n_episodes) if episodes is None else np.asarray(episodes, np.int64)
    # The episodes that fulfilled a command (a Kitchen demo that did 4 tasks), with it.
    commands = episode_commands(data, env, task, pool.tolist())
    if not commands:
        raise DataError(f"{data}: none of its {len(pool)} episodes gives a {env} goal")
    candidates = list(commands)
    # Built from each evaluation episode's own scene where the goal depends on it.
    obs = store.read(obs_key) if task.scene_goal is None else None
    goals = []
    for seed in seeds:
        pick = np.random.default_rng([GOAL_STREAM, int(seed)]).integers(len(candidates))
        episode = candidates[int(pick)]
        observed = None
        if obs is not None:
            steps = obs[store.episode_slice(episode)]
            observed = commanded_observations(steps, window, source, env)
        goals.append(
            CommandedGoal(
                seed=int(seed),
                observations=observed,
                command=commands[episode],
                source={"data": str(data), "episode": episode},
            )
        )
    return goals


def write_goals(path: Path, env: str, goals: Sequence[CommandedGoal]) -> None:
    from vqbet_cli.artifacts.files import atomic_write_text

    payload = {
        "format": GOALS_FORMAT,
        "version": GOALS_VERSION,
        "env": env,
        "goals": [goal.as_json() for goal in goals],
    }
    atomic_write_text(Path(path), json.dumps(payload, indent=1) + "\n")


def read_goals(
    path: Path, env: str, window: int, obs_dim: int, seeds: Sequence[int]
) -> list[CommandedGoal]:
    """The goals of a goals file for `seeds`, checked against the policy (its goal window
    and observation size) and the environment; one clear line for anything that does not
    fit."""
    try:
        payload = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UsageError(f"{path}: no such goals file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path}: not a goals file ({exc})") from None
    if not isinstance(payload, dict) or payload.get("format") != GOALS_FORMAT:
        raise UsageError(f'{path}: not a goals file (no "format": "{GOALS_FORMAT}")')
    if payload.get("env") not in (None, env):
        raise UsageError(f"{path}: goals for {payload.get('env')}, not {env}")
    task = goal_task(env)
    by_seed = {}
    for entry in payload.get("goals", []):
        goal = _goal_entry(path, entry, window, obs_dim, scene=task.scene_goal is not None)
        try:
            task.reset_options(goal.command)  # a command that does not fit is refused here
        except (KeyError, TypeError, ValueError):
            raise UsageError(
                f"{path}: goal for seed {goal.seed} commands {goal.command}; {env} goals"
                f" take {task.keys_help}"
            ) from None
        by_seed[goal.seed] = goal
    absent = [seed for seed in seeds if seed not in by_seed]
    if absent:
        raise UsageError(
            f"{path}: no goal for episode seed {absent[0]} ({len(absent)} of {len(seeds)}"
            " seeds have none)"
        )
    return [by_seed[seed] for seed in seeds]


def _goal_entry(
    path: Path, entry: Any, window: int, obs_dim: int, scene: bool = False
) -> CommandedGoal:
    """One goal of a file; `scene`: the environment builds the observations where the
    entry gives none."""
    if not isinstance(entry, dict) or not isinstance(entry.get("command"), dict):
        raise UsageError(f"{path}: each goal needs a seed, a command and observations")
    if scene and "observations" not in entry:
        try:
            seed = int(entry["seed"])
        except (KeyError, TypeError, ValueError):
            raise UsageError(f"{path}: each goal needs a seed and a command") from None
        return CommandedGoal(seed, None, dict(entry["command"]), dict(entry.get("source") or {}))
    try:
        seed = int(entry["seed"])
        obs = np.asarray(entry["observations"], dtype=np.float32)
    except (KeyError, TypeError, ValueError):
        raise UsageError(f"{path}: each goal needs a seed, a command and observations") from None
    given = tuple(obs.shape)
    if given == (obs_dim,):  # one observation, repeated over the goal window
        obs = np.repeat(obs[None], window, axis=0)
    if obs.shape != (window, obs_dim):
        raise UsageError(
            f"{path}: goal for seed {seed} has observations of shape {given};"
            f" the policy takes ({window}, {obs_dim}) or ({obs_dim},)"
        )
    if not np.isfinite(obs).all():
        raise UsageError(f"{path}: goal for seed {seed} holds NaN or inf")
    return CommandedGoal(seed, obs, dict(entry["command"]), dict(entry.get("source") or {}))


def commanded_goals(
    goals: str, policy: Any, env: str, seeds: Sequence[int], data: Path | None = None
) -> tuple[list[CommandedGoal], str]:
    """`vqbet eval --goals`: "random" draws one goal per seed from `data` (default: the
    policy's training data; of that data, its held-out episodes), anything else is a goals
    file. Returns the goals and a line saying where they came from."""
    if not policy.goal_window:
        raise UsageError("the policy is not goal-conditioned: it takes no goals")
    if goals != "random":
        return read_goals(Path(goals), env, policy.goal_window, policy.obs_dim, seeds), goals
    root = Path(str(policy.info.get("path", "")).split("@")[0])
    recorded = policy.info.get("data")
    if data is not None and _is_training_data(data, policy.info):
        recorded = str(data)  # the training data found elsewhere: its held-out episodes
    elif data is not None:
        drawn = draw_goals(data, env, policy.goal_window, seeds, source=policy.goal_source)
        return drawn, _drawn_from(env, "its episodes", data, policy.goal_source)
    return held_out_goals(root, env, policy.goal_window, seeds, recorded, policy.goal_source)


def _is_training_data(data: Path, info: dict[str, Any]) -> bool:
    from vqbet_cli.data.store import EpisodeStore

    fingerprint = info.get("data_fingerprint")
    return bool(fingerprint) and EpisodeStore.open(data).fingerprint() == fingerprint


def held_out_goals(
    root: Path,
    env: str,
    window: int,
    seeds: Sequence[int],
    recorded: str | None = None,
    source: str = "final",
) -> tuple[list[CommandedGoal], str]:
    """Goals drawn from the episodes a run (or policy folder) `root` held out of its
    training data (all its episodes where it held none out), built for a policy trained on
    `source` goals, and a line saying so."""
    data = _training_data(root, recorded)
    episodes = _held_out(root, data)
    drawn = draw_goals(data, env, window, seeds, episodes, source)
    kind = f"{len(episodes)} held-out episodes" if episodes is not None else "its episodes"
    return drawn, _drawn_from(env, kind, data, source)


def _drawn_from(env: str, episodes: str, data: Any, source: str = "final") -> str:
    """The line that says where random goals came from."""
    if goal_task(env).scene_goal is not None:
        return f"random: commands of {episodes} of {data} (goals built from each scene)"
    if source == "sequence":
        return f"random: sub-goal steps, in order, of {episodes} of {data}"
    return f"random: final observations of {episodes} of {data}"


def _training_data(root: Path, recorded: str | None) -> Path:
    from vqbet_cli.artifacts.runs import load_run_config, locate_data

    if recorded is not None and Path(recorded).exists():
        return Path(recorded)
    if recorded is None and (root / "config.yaml").exists():
        recorded = load_run_config(root).data
    located = locate_data(recorded, root) if recorded else None
    if located is None:
        where = recorded or "not recorded"
        raise UsageError(
            f"--goals random draws goals from the policy's training data ({where}), which is"
            " not here: pass --goal-data STORE"
        )
    return Path(located)


def _held_out(root: Path, data: Path) -> list[int] | None:
    """The episodes of `data` the policy did not train on: from its run's config (the split
    training made), else from its metrics.json; None where neither says (all episodes)."""
    from vqbet_cli.artifacts.runs import POLICY, load_run_config
    from vqbet_cli.data.demonstrations import policy_split
    from vqbet_cli.data.store import EpisodeStore

    if (root / "config.yaml").exists() and (root / POLICY).is_dir():
        _, held = policy_split(EpisodeStore.open(data).n_episodes, load_run_config(root))
        return held.tolist() or None
    metrics = root / POLICY / "metrics.json"
    if metrics.exists():
        held = json.loads(metrics.read_text()).get("holdout_episodes")
        return list(held) if held else None
    return None
