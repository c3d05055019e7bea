"""The fixed-rate control loop of `vqbet deploy`.

Each tick: read the robot, ask the policy, and send the limited action, then sleep to the
next tick of the `hz` grid. A tick whose read + inference overran its deadline (default:
the period) is a deadline miss, handled by `on_miss`:
- `hold`: the late action is dropped and the last applied one sent again;
- `skip`: nothing is sent this tick;
- `stop`: the late action is sent, but `max_misses` misses in a row stop the robot.
A watchdog stops the robot if the loop goes silent (a stalled policy or driver) for longer
than `watchdog_s` while a command may be live; between episodes the robot is stopped and the
watchdog disarmed, so writing the recording or resetting a scene is never taken for a stall.
Readings are checked before the policy sees them: a reading with NaN or infinity stops the
robot, and so do more repeated (stale) readings in a row than `max_stale`. A runstop pressed
between the reading and the command blocks the command and stops the robot; the loop goes on
sending nothing until it is released. Ctrl-C (and SIGTERM, see `vqbet_cli.signals`) stops the
robot first, then records the interrupted episode and closes the recording. Whatever ends the
run early, the robot is stopped before anything else is done.
"""

from __future__ import annotations

import time
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from vqbet_cli.errors import UsageError
from vqbet_cli.robots.interface import STATE_KEY, Robot, policy_input
from vqbet_cli.robots.recording import STOP_REASONS, Recording, RecordingError, StepLog
from vqbet_cli.robots.watchdog import Watchdog

if TYPE_CHECKING:
    from vqbet_cli.evaluate.goals import CommandedGoal

MISS_POLICIES = ("hold", "skip", "stop")
WARM_UP_CALLS = 3
Progress = Callable[[int, int], None]


@dataclass
class LoopConfig:
    hz: float = 10.0
    episodes: int = 1
    seed: int = 100000  # episode i is named (and, simulated, reset) with seed + i
    max_seconds: float | None = None  # per episode
    max_steps: int | None = None  # per episode
    on_miss: str = "hold"
    max_misses: int = 3
    deadline_s: float | None = None  # default: one period
    watchdog_s: float | None = None  # default: max(0.5 s, 5 periods)
    max_stale: int | None = None  # stale readings in a row; default: the watchdog's periods
    duration_s: float | None = None  # no episode starts after this many seconds of the run
    dry_run: bool = False

    @property
    def period(self) -> float:
        return 1.0 / self.hz

    def validate(self) -> None:
        if not self.hz > 0:
            raise UsageError("--hz must be > 0")
        if self.seed < 0:
            raise UsageError("--seed must be >= 0")
        if self.episodes < 1:
            raise UsageError("--episodes must be >= 1")
        if self.on_miss not in MISS_POLICIES:
            raise UsageError(f"--on-miss must be one of {', '.join(MISS_POLICIES)}")
        if self.max_misses < 1:
            raise UsageError("--max-misses must be >= 1")
        # Each limit under the name a user sets it by (deadline_s is the library's alone).
        limits = {
            "max_seconds": "--max-seconds",
            "max_steps": "--max-steps",
            "deadline_s": "deadline_s",
            "watchdog_s": "--watchdog",
            "duration_s": "--duration",
        }
        for name, option in limits.items():
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise UsageError(f"{option} must be > 0")
        if self.watchdog_timeout <= self.period:
            raise UsageError("the watchdog timeout must be longer than one control period")
        if self.max_stale is not None and self.max_stale < 1:
            raise UsageError("--max-stale must be >= 1")

    @property
    def deadline(self) -> float:
        return self.deadline_s if self.deadline_s is not None else self.period

    @property
    def watchdog_timeout(self) -> float:
        return self.watchdog_s if self.watchdog_s is not None else max(0.5, 5 * self.period)

    @property
    def stale_limit(self) -> int:
        """Repeated readings tolerated in a row: by default as many periods as the watchdog
        tolerates silence, since a stream of old readings is as blind as a silent one."""
        if self.max_stale is not None:
            return self.max_stale
        return max(1, int(self.watchdog_timeout * self.hz))


@dataclass
class EpisodeLog:
    """One episode: its steps until they are recorded, and its counts for the summary."""

    seed: int
    steps: list[StepLog] = field(default_factory=list)  # emptied once recorded
    reason: str = "done"
    misses: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    recorded: bool = False
    n_steps: int = 0
    n_sent: int = 0
    limit_hits: int = 0
    stale: int = 0

    def add(self, step: StepLog) -> None:
        self.steps.append(step)
        self.n_steps += 1
        self.n_sent += int(step.sent)
        self.limit_hits += step.limit_hits
        self.stale += int(step.stale)

    def meta(self) -> dict[str, Any]:
        """Per-episode metadata of the recording."""
        return {
            "seed": np.int64(self.seed),
            "stop_reason": np.int64(STOP_REASONS.index(self.reason)),
            "deadline_misses": np.int64(self.misses),
            "limit_hits": np.int64(self.limit_hits),
            "success": np.bool_(bool(self.info.get("success", False))),
        }


@dataclass
class DeploySummary:
    robot: str
    hz: float
    dry_run: bool
    episodes: list[EpisodeLog] = field(default_factory=list)
    limit_activations: dict[str, int] = field(default_factory=dict)
    runstop_blocks: int = 0
    recording: str | None = None
    watchdog_fired: bool = False
    stopped_by: str | None = None  # what ended the whole run early, if anything
    env_metrics: dict[str, Any] = field(default_factory=dict)  # simulated robots
    # Every step's timings, compactly: the steps themselves are let go once recorded, so a
    # long deployment's memory stays flat.
    inference_ms: array = field(default_factory=lambda: array("d"))
    period_ms: array = field(default_factory=lambda: array("d"))

    def note_step(self, step: StepLog) -> None:
        self.inference_ms.append(step.inference_ms)
        if step.period_ms > 0:
            self.period_ms.append(step.period_ms)

    def as_dict(self) -> dict[str, Any]:
        periods = np.frombuffer(self.period_ms, dtype=np.float64)
        jitter = np.abs(periods - 1000.0 / self.hz)
        return {
            "robot": self.robot,
            "hz": self.hz,
            "dry_run": self.dry_run,
            "episodes": len(self.episodes),
            "steps": sum(e.n_steps for e in self.episodes),
            "sent": sum(e.n_sent for e in self.episodes),
            "stale_readings": sum(e.stale for e in self.episodes),
            "inference_ms": _percentiles(np.frombuffer(self.inference_ms, dtype=np.float64)),
            "period_ms": _percentiles(periods),
            "jitter_ms_p99": _percentiles(jitter)["p99"],
            "deadline_misses": sum(e.misses for e in self.episodes),
            "limit_activations": dict(sorted(self.limit_activations.items())),
            "limit_activations_total": sum(self.limit_activations.values()),
            "runstop_blocks": self.runstop_blocks,
            "watchdog_fired": self.watchdog_fired,
            "stopped_by": self.stopped_by,
            "recording": self.recording,
            "per_episode": [
                {
                    "seed": e.seed,
                    "steps": e.n_steps,
                    "reason": e.reason,
                    "misses": e.misses,
                    # The environment's own counts (a simulated robot's) never replace the
                    # loop's: its "steps" are the commands it applied, fewer after a miss.
                    **{f"env_{k}" if k in _LOOP_FIELDS else k: v for k, v in e.info.items()},
                }
                for e in self.episodes
            ],
            **({"env_metrics": self.env_metrics} if self.env_metrics else {}),
        }


_LOOP_FIELDS = ("seed", "steps", "reason", "misses")


def _percentiles(values: np.ndarray) -> dict[str, float]:
    if not len(values):
        return {"p50": 0.0, "p99": 0.0}
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99))}


class DeployInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during deployment: the robot was stopped, the recording closed."""

    def __init__(self, summary: DeploySummary) -> None:
        where = f"; recording in {summary.recording}" if summary.recording else ""
        super().__init__(f"interrupted: robot stopped{where}")
        self.summary = summary


class _RunEnded(Exception):
    """Internal: a safety stop that ends the whole run (watchdog, deadline misses)."""


def run_deployment(
    robot: Robot,
    policy: Any,
    cfg: LoopConfig,
    recording: Recording | None = None,
    progress: Progress | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    goals: Sequence[CommandedGoal] | None = None,
) -> DeploySummary:
    """Run `cfg.episodes` episodes of `policy` on the connected `robot`.

    Raises DeployInterrupted on Ctrl-C, with the robot stopped and the recording closed.
    A safety stop (watchdog, deadline misses, stale or non-finite readings) ends the run
    early; `summary.stopped_by` says which. A recording that can no longer be written
    raises RecordingError once the robot is stopped and the recording closed. A
    goal-conditioned policy takes `goals`, one per episode (evaluate/goals.py)."""
    cfg.validate()
    summary = DeploySummary(robot=robot.spec.name, hz=cfg.hz, dry_run=cfg.dry_run)
    _warm_up(policy, robot)
    watchdog = Watchdog(cfg.watchdog_timeout, robot.stop)
    episode: EpisodeLog | None = None
    run_start = clock()

    def end_early(reason: str | None) -> None:
        """Stop the robot first, then keep the unfinished episode's steps."""
        robot.stop()
        watchdog.disarm()
        if episode is not None and not episode.recorded:
            episode.reason = reason or episode.reason
            _record(recording, episode)

    try:
        with watchdog:
            for index in range(cfg.episodes):
                if cfg.duration_s is not None and clock() - run_start >= cfg.duration_s:
                    break
                episode = EpisodeLog(seed=cfg.seed + index)
                summary.episodes.append(episode)
                try:
                    goal = goals[index] if goals is not None else None
                    _run_episode(
                        robot,
                        policy,
                        cfg,
                        episode,
                        summary,
                        watchdog,
                        clock,
                        sleep,
                        recording,
                        goal,
                    )
                finally:
                    episode.info = robot.episode_info()
                robot.stop()
                watchdog.disarm()  # stopped: the time until the next episode is not guarded
                _record(recording, episode)
                if progress:
                    progress(index + 1, cfg.episodes)
    except _RunEnded:
        end_early(None)  # the reason (watchdog, deadline, readings) is already set
    except RecordingError:
        end_early("recorder")
        _finish(summary, robot, recording)
        raise
    except KeyboardInterrupt:
        end_early("interrupted")
        _finish(summary, robot, recording)
        raise DeployInterrupted(summary) from None
    except BaseException:
        # An error ends the run, but what was recorded up to it is kept for diagnosis.
        end_early("error")
        _finish(summary, robot, recording)
        raise
    _finish(summary, robot, recording)
    summary.watchdog_fired = watchdog.fired
    return summary


def _record(recording: Recording | None, episode: EpisodeLog) -> None:
    """Write an episode to the recording, once, and let its steps go."""
    episode.recorded = True
    steps, episode.steps = episode.steps, []
    if recording is not None:
        recording.add_episode(steps, episode.meta())


def _warm_up(policy: Any, robot: Robot) -> None:
    """Untimed predictions: the policy builds and optimises its fast path (the graph
    executor specialises over its first calls) before the clock runs."""
    policy.reset(1)
    spec = robot.spec
    if STATE_KEY in spec.observation:
        blank: Any = np.zeros(spec.state_dim, dtype=np.float32)
    else:  # named parts: blank frames (uint8) and zero state parts
        blank = {
            name: np.zeros(shape, dtype=np.uint8 if len(shape) == 3 else np.float32)
            for name, shape in spec.observation.items()
        }
    if getattr(policy, "goal_window", 0):
        policy.set_goals(np.zeros((1, policy.obs_dim), dtype=np.float32))
    for _ in range(WARM_UP_CALLS):
        policy.act(blank)


def _command_goal(robot: Robot, policy: Any, goal: CommandedGoal) -> None:
    """Give the policy its goal: the goal's observations, or, where the goal depends on the
    scene (BlockPush), those built from the episode's first reading."""
    from vqbet_cli.envs.registry import get_spec

    task = get_spec(robot.spec.env).goals if robot.spec.env else None
    first = None
    if goal.observations is None:
        first = policy_input(robot.get_observation(), policy)
    policy.set_goals(goal.goal_window(task, first, policy.goal_window)[None])


def _run_episode(
    robot: Robot,
    policy: Any,
    cfg: LoopConfig,
    episode: EpisodeLog,
    summary: DeploySummary,
    watchdog: Watchdog,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    recording: Recording | None = None,
    goal: CommandedGoal | None = None,
) -> None:
    robot.begin_episode(episode.seed, None if goal is None else goal.command)
    # Each episode samples from its own stream, keyed by its seed as in `vqbet eval`.
    policy.reset(1, keys=[episode.seed])
    if goal is not None:
        _command_goal(robot, policy, goal)
    watchdog.arm()
    start = next_tick = clock()
    previous_tick: float | None = None
    last_sent: np.ndarray | None = None
    misses_in_row = stale_in_row = 0
    blocked = False  # the previous command was refused by the runstop
    while True:
        if robot.episode_done():
            episode.reason = "done"
            return
        if cfg.max_steps is not None and episode.n_steps >= cfg.max_steps:
            episode.reason = "max_steps"
            return
        tick = clock()
        if cfg.max_seconds is not None and tick - start >= cfg.max_seconds:
            episode.reason = "max_seconds"
            return
        watchdog.beat()
        obs = robot.get_observation()
        stale_in_row = stale_in_row + 1 if obs.stale else 0
        _check_reading(obs.state, stale_in_row, cfg, episode, summary)
        t0 = clock()
        wanted = np.asarray(policy.act(policy_input(obs, policy)), dtype=np.float64)
        inference = clock() - t0
        watchdog.beat()
        if watchdog.fired:
            episode.reason = "watchdog"
            summary.watchdog_fired = True
            summary.stopped_by = f"watchdog: the loop was silent for {watchdog.stalled_s:.2f} s"
            raise _RunEnded
        if recording is not None:
            recording.check()  # no command goes out unless its step can be recorded
        late = clock() - tick > cfg.deadline
        to_send: np.ndarray | None = wanted
        if late:
            episode.misses += 1
            misses_in_row += 1
            if cfg.on_miss == "hold":
                to_send = last_sent
            elif cfg.on_miss == "skip":
                to_send = None
            elif misses_in_row >= cfg.max_misses:
                episode.reason = "deadline"
                summary.stopped_by = f"{misses_in_row} deadline misses in a row"
                raise _RunEnded
        else:
            misses_in_row = 0
        applied, hits, sent, refused = _command(
            robot,
            to_send if to_send is not None else wanted,
            cfg,
            send=to_send is not None,
            summary=summary,
        )
        if refused and not blocked:
            robot.stop()  # the runstop was pressed: whatever the driver was doing, stop it
        blocked = refused
        for hit in hits:
            summary.limit_activations[hit] = summary.limit_activations.get(hit, 0) + 1
        if sent:
            last_sent = applied
        step = StepLog(
            obs=np.asarray(obs.state, dtype=np.float32),
            policy_action=wanted,
            action=applied,
            sent=sent,
            timestamp=tick - start,
            inference_ms=inference * 1000,
            period_ms=0.0 if previous_tick is None else (tick - previous_tick) * 1000,
            limit_hits=len(hits),
            late=late,
            frames=obs.frames,
            stale=obs.stale,
            parts={k: v for k, v in obs.values.items() if k != STATE_KEY},
        )
        episode.add(step)
        summary.note_step(step)
        previous_tick = tick
        next_tick += cfg.period
        wait = next_tick - clock()
        if wait > 0:
            sleep(wait)
        elif wait < -cfg.period:
            next_tick = clock()  # far behind: restart the grid instead of bursting


def _check_reading(
    state: np.ndarray, stale_in_row: int, cfg: LoopConfig, episode: EpisodeLog, summary: Any
) -> None:
    """End the run on a reading no policy should act on."""
    if not np.isfinite(state).all():
        episode.reason = "bad_observation"
        summary.stopped_by = (
            f"the robot gave a non-finite reading (NaN or inf) at step {episode.n_steps}"
            f" of episode {episode.seed}"
        )
        raise _RunEnded
    if stale_in_row > cfg.stale_limit:
        episode.reason = "stale"
        summary.stopped_by = (
            f"{stale_in_row} stale readings in a row (the driver or a camera is dropping frames)"
        )
        raise _RunEnded


def _command(
    robot: Robot, action: np.ndarray, cfg: LoopConfig, *, send: bool, summary: DeploySummary
) -> tuple[np.ndarray, list[str], bool, bool]:
    """Limit `action` and send it unless this is a dry run, a skipped tick or a runstop.
    Returns (the action as limited, the limits it hit, whether it was sent, whether the
    runstop refused it)."""
    if not send or cfg.dry_run:
        limited, hits = robot.limit(action)
        return limited, (hits if send else []), False, False
    applied, hits = robot.send_action(action)
    if applied is None:  # the runstop is engaged
        summary.runstop_blocks += 1
        limited, _ = robot.limit(action)
        return limited, hits, False, True
    return applied, hits, True, False


def _finish(summary: DeploySummary, robot: Robot, recording: Recording | None) -> None:
    if recording is not None:
        path = recording.close()
        summary.recording = str(path) if path is not None else None
    # A simulated robot keeps each episode as `vqbet eval` does: summarised the same way,
    # the environment's metrics with its outcome labels.
    outcomes = getattr(robot, "outcomes", None)
    env = getattr(robot, "env_name", None)
    if outcomes and env:
        from vqbet_cli.evaluate.rollouts import summarise

        summary.env_metrics = summarise(env, [e.seed for e in outcomes], outcomes)
