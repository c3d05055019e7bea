"""Deployment recordings: every episode's observations, applied actions and timings in the
episode-store format, so deployment data can be inspected, validated and trained on.

The store is written beside its destination under a temporary name; each finished episode
is flushed at once, and closing (also after Ctrl-C, with the interrupted episode's steps
kept) moves it into place.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts import ensure_writable_target, replace_path
from vqbet_cli.data.store import EpisodeStore

# Why an episode ended, stored per episode as an integer (`meta/stop_reason`).
STOP_REASONS = (
    "done",
    "max_steps",
    "max_seconds",
    "deadline",
    "watchdog",
    "interrupted",
    "error",
)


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


class DeployRecording:
    def __init__(
        self, out: Path, *, env: str | None, hz: float, force: bool, attrs: dict[str, Any]
    ) -> None:
        self.out = Path(out)
        ensure_writable_target(self.out, force)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(
            tempfile.mkdtemp(prefix=f".{self.out.name}.", suffix=".partial", dir=self.out.parent)
        )
        self._env, self._hz, self._attrs = env, hz, attrs
        # Created with the first episode, when it is known which cameras there are.
        self.store: EpisodeStore | None = None
        self.closed = False

    def add_episode(self, steps: list[StepLog], meta: dict[str, Any]) -> None:
        if not steps:
            return
        data = {
            "obs": np.stack([s.obs for s in steps]).astype(np.float32),
            "action": np.stack([s.action for s in steps]).astype(np.float32),
            "policy_action": np.stack([s.policy_action for s in steps]).astype(np.float32),
            "sent": np.array([s.sent for s in steps], dtype=bool),
            "late": np.array([s.late for s in steps], dtype=bool),
            "timestamp": np.array([s.timestamp for s in steps], dtype=np.float64),
            "inference_ms": np.array([s.inference_ms for s in steps], dtype=np.float32),
            "period_ms": np.array([s.period_ms for s in steps], dtype=np.float32),
            "limit_hits": np.array([s.limit_hits for s in steps], dtype=np.int32),
        }
        for name in steps[0].frames:
            data[f"camera_{name}"] = np.stack([s.frames[name] for s in steps])
        if self.store is None:
            self.store = EpisodeStore.create(
                self._tmp,
                env=self._env,
                fps=self._hz,
                obs_keys=["obs"],
                action_keys=["action"],
                image_keys=sorted(k for k in data if k.startswith("camera_")),
                attrs={"source": "vqbet deploy", "stop_reasons": list(STOP_REASONS), **self._attrs},
            )
        self.store.append_episode(data, {k: np.asarray(v) for k, v in meta.items()})
        self.store.flush()  # each episode is on disk as soon as it ends

    @property
    def episodes(self) -> int:
        return self.store.n_episodes if self.store is not None else 0

    def close(self) -> Path | None:
        """Move the recording into place; None (and nothing written) when it is empty."""
        if self.closed:
            return self.out if self.out.exists() else None
        self.closed = True
        if self.store is not None:
            self.store.close()
        if self.episodes == 0:
            shutil.rmtree(self._tmp, ignore_errors=True)
            return None
        replace_path(self._tmp, self.out)
        return self.out

    def discard(self) -> None:
        self.closed = True
        shutil.rmtree(self._tmp, ignore_errors=True)
