"""Deployment recordings: every episode's observations, applied actions and timings in the
episode-store format, so deployment data can be inspected, validated and trained on.

The store is written beside its destination under a temporary name; each finished episode
is flushed at once, and closing (also after Ctrl-C, with the interrupted episode's steps
kept) moves it into place. `DeployRecording` writes in the calling process; `vqbet deploy`
uses `robots.recorder.BackgroundRecording`, which does the same work in a child process so
that a slow disk never holds up the control loop.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vqbet_cli.artifacts.files import ensure_writable_target, naming, replace_path
from vqbet_cli.data.store import EpisodeStore
from vqbet_cli.errors import VqbetError
from vqbet_cli.observations import image_keys

# Why an episode ended, stored per episode as an integer (`meta/stop_reason`). New reasons
# are appended, so the integers in older recordings keep their meaning.
STOP_REASONS = (
    "done",
    "max_steps",
    "max_seconds",
    "deadline",
    "watchdog",
    "interrupted",
    "error",
    "stale",  # too many repeated readings in a row (a camera or driver dropping frames)
    "bad_observation",  # a reading with NaN or infinity
    "recorder",  # the recording could no longer be written
)


class RecordingError(VqbetError):
    """The recording could not be written (its writer died, or the disk refused)."""

    exit_code = 74


@dataclass
class StepLog:
    """One control step as recorded."""

    obs: np.ndarray  # the state the policy saw
    policy_action: np.ndarray  # what the policy asked for
    action: np.ndarray  # what was applied after the limits (or would have been: not sent)
    sent: bool
    timestamp: float  # seconds since the episode began
    inference_ms: float
    period_ms: float  # since the previous step began (0 for the first)
    limit_hits: int
    late: bool
    frames: dict[str, np.ndarray] = field(default_factory=dict)
    stale: bool = False  # the driver repeated an earlier reading
    # A policy over named parts: each part it saw (camera images, state parts), recorded
    # under its own name so the recording trains with the same observation spec.
    parts: dict[str, np.ndarray] = field(default_factory=dict)


def episode_arrays(steps: list[StepLog]) -> dict[str, np.ndarray]:
    """One episode's steps as the store's per-key arrays."""
    data = {
        "obs": np.stack([s.obs for s in steps]).astype(np.float32),
        "action": np.stack([s.action for s in steps]).astype(np.float32),
        "policy_action": np.stack([s.policy_action for s in steps]).astype(np.float32),
        "sent": np.array([s.sent for s in steps], dtype=bool),
        "late": np.array([s.late for s in steps], dtype=bool),
        "stale": np.array([s.stale for s in steps], dtype=bool),
        "timestamp": np.array([s.timestamp for s in steps], dtype=np.float64),
        "inference_ms": np.array([s.inference_ms for s in steps], dtype=np.float32),
        "period_ms": np.array([s.period_ms for s in steps], dtype=np.float32),
        "limit_hits": np.array([s.limit_hits for s in steps], dtype=np.int32),
    }
    for name in steps[0].parts:
        data[name] = np.stack([s.parts[name] for s in steps])
    for name in steps[0].frames:
        data[f"camera_{name}"] = np.stack([s.frames[name] for s in steps])
    return data


@dataclass(frozen=True)
class RecordingTarget:
    """Where a recording goes and what its store says of itself (picklable, for a child)."""

    out: Path
    tmp: Path  # the store while it is written, beside `out`
    env: str | None
    hz: float
    attrs: dict[str, Any]

    @classmethod
    def prepare(
        cls, out: Path, *, env: str | None, hz: float, force: bool, attrs: dict[str, Any]
    ) -> RecordingTarget:
        """Refuse an output that exists (without force) or cannot be written, and make the
        temporary folder, before anything moves."""
        out = Path(out)
        ensure_writable_target(out, force)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
        return cls(out, tmp, env, hz, dict(attrs))


class Recording(Protocol):
    """What the control loop needs of a recording (DeployRecording, BackgroundRecording)."""

    closed: bool

    def add_episode(self, steps: list[StepLog], meta: dict[str, Any]) -> None: ...

    def check(self) -> None: ...

    def close(self) -> Path | None: ...

    def discard(self) -> None: ...


class DeployRecording:
    """A recording written in this process."""

    def __init__(
        self,
        out: Path,
        *,
        env: str | None,
        hz: float,
        force: bool,
        attrs: dict[str, Any],
        target: RecordingTarget | None = None,
    ) -> None:
        self.target = target or RecordingTarget.prepare(
            out, env=env, hz=hz, force=force, attrs=attrs
        )
        self.out = self.target.out
        # Created with the first episode, when it is known which cameras there are; an
        # existing store in the folder (a child's work, taken over) is appended to.
        self.store: EpisodeStore | None = None
        if (self.target.tmp / ".zattrs").exists():
            self.store = EpisodeStore.open(self.target.tmp, mode="a")
        self.closed = False

    @classmethod
    def resume(cls, target: RecordingTarget) -> DeployRecording:
        return cls(target.out, env=target.env, hz=target.hz, force=True, attrs={}, target=target)

    def add_episode(self, steps: list[StepLog], meta: dict[str, Any]) -> None:
        if steps:
            self.add_arrays(episode_arrays(steps), meta)

    def add_arrays(self, data: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        # A refused write names the recording, not its temporary folder.
        with naming(self.out, temporary=self.target.tmp):
            self._write(data, meta)

    def _write(self, data: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        if self.store is None:
            target = self.target
            self.store = EpisodeStore.create(
                target.tmp,
                env=target.env,
                fps=target.hz,
                obs_keys=["obs"],
                action_keys=["action"],
                image_keys=image_keys(data),
                attrs={
                    "source": "vqbet deploy",
                    "stop_reasons": list(STOP_REASONS),
                    **target.attrs,
                },
            )
        self.store.append_episode(data, {k: np.asarray(v) for k, v in meta.items()})
        self.store.flush()  # each episode is on disk as soon as it ends

    def check(self) -> None:
        """Raise RecordingError if the recording can no longer be written (never, here)."""

    @property
    def episodes(self) -> int:
        return self.store.n_episodes if self.store is not None else 0

    def close(self) -> Path | None:
        """Move the recording into place; None (and nothing written) when it is empty."""
        if self.closed:
            return self.out if self.out.exists() else None
        self.closed = True
        if self.store is not None:
            with naming(self.out, temporary=self.target.tmp):
                self.store.close()
        if self.episodes == 0:
            shutil.rmtree(self.target.tmp, ignore_errors=True)
            return None
        replace_path(self.target.tmp, self.out)
        return self.out

    def discard(self) -> None:
        self.closed = True
        shutil.rmtree(self.target.tmp, ignore_errors=True)
