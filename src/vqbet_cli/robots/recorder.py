"""A deployment recording written by a child process, off the control loop.

The loop hands each finished episode to the child over a pipe and goes on; the child
compresses and writes it, then confirms. A slow disk therefore delays nothing the robot
does, and the steps the child has not confirmed stay in the loop's process until it does.

If the child dies (killed, out of memory) or its disk refuses a write, `check` raises
`RecordingError`; the loop then stops the robot and this process takes the recording
over: it cuts the store back to the episodes the child confirmed, writes the rest itself
and moves the store into place, so the recording holds every step up to the fault.

The child ignores Ctrl-C and SIGTERM (a terminal sends Ctrl-C to the whole process group)
and ends when told to, or when this process is gone: then it closes the store with what it
has, so even a killed `vqbet deploy` leaves a valid recording of its finished episodes.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import queue
import shutil
import signal
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.data.store import keep_first_episodes
from vqbet_cli.robots.recording import (
    DeployRecording,
    RecordingError,
    RecordingTarget,
    StepLog,
    episode_arrays,
)

RECORDER_NAME = "vqbet-recorder"
Episode = tuple[dict[str, np.ndarray], dict[str, Any]]


class BackgroundRecording:
    """The interface of `DeployRecording`, with the writing done in a child process."""

    def __init__(
        self, out: Path, *, env: str | None, hz: float, force: bool, attrs: dict[str, Any]
    ) -> None:
        self.target = RecordingTarget.prepare(out, env=env, hz=hz, force=force, attrs=attrs)
        self.out = self.target.out
        self.closed = False
        self._confirmed = 0  # episodes the child has written and flushed
        self._unconfirmed: list[Episode] = []
        self._taken_over: DeployRecording | None = None
        self._failure: str | None = None
        # Spawned, not forked: the child must not inherit torch's or zarr's threads.
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._proc = context.Process(
            target=_serve, args=(child, self.target), name=RECORDER_NAME, daemon=False
        )
        try:
            self._proc.start()
        except BaseException:
            shutil.rmtree(self.target.tmp, ignore_errors=True)
            raise
        child.close()
        self._wait_until_ready()

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    @property
    def episodes(self) -> int:
        if self._taken_over is not None:
            return self._taken_over.episodes
        return self._confirmed + len(self._unconfirmed)

    def add_episode(self, steps: list[StepLog], meta: dict[str, Any]) -> None:
        if not steps:
            return
        episode = (episode_arrays(steps), {k: np.asarray(v) for k, v in meta.items()})
        if self._taken_over is not None:
            self._taken_over.add_arrays(*episode)
            return
        self._unconfirmed.append(episode)
        try:
            self._conn.send(("episode", episode))
        except (BrokenPipeError, EOFError, OSError):
            self._fail(self._ended())
        self.check()

    def check(self) -> None:
        """Read the child's confirmations; raise RecordingError if it can write no more."""
        if self._taken_over is not None or self.closed:
            return
        self._read_answers()
        if self._failure is None and not self._proc.is_alive():
            self._read_answers()  # what it said before it ended
            if self._failure is None:
                self._fail(self._ended())
        if self._failure is not None:
            self._take_over()
            raise RecordingError(
                f"{self._failure}; the recording keeps every step up to it ({self.out})"
            )

    def close(self) -> Path | None:
        """Wait for the child to write everything, then move the recording into place."""
        if self.closed:
            return self.out if self.out.exists() else None
        # Closed even if what follows fails (a full disk): a later discard() must not delete
        # the episodes already written, which stay in the temporary store.
        self.closed = True
        if self._taken_over is None:
            try:
                self._conn.send(("close", None))
                self._wait_for_child()
            except (BrokenPipeError, EOFError, OSError):
                self._fail(self._ended())
            if self._failure is not None or self._proc.exitcode != 0:
                self._take_over()
        if self._taken_over is not None:
            return self._taken_over.close()
        return self.out if self.out.exists() else None

    def discard(self) -> None:
        self.closed = True
        if self._proc.is_alive():
            try:
                self._conn.send(("discard", None))
                self._proc.join(timeout=30)
            except (BrokenPipeError, OSError):
                pass
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        shutil.rmtree(self.target.tmp, ignore_errors=True)

    # ----- internals ----------------------------------------------------------------
    def _wait_until_ready(self, timeout_s: float = 120.0) -> None:
        """Block until the child runs, so that a child that cannot start is known before
        anything moves."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._conn.poll(0.1):
                try:
                    kind, _ = self._conn.recv()
                except (EOFError, OSError):
                    break
                if kind == "ready":
                    return
            elif not self._proc.is_alive():
                break
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join()
        shutil.rmtree(self.target.tmp, ignore_errors=True)
        raise RecordingError(
            f"{self.out}: the recording process could not start"
            f" ({_exit_description(self._proc)}); a Python script that deploys with a"
            " recording must guard its entry point with `if __name__ == '__main__':`"
            " (the process is spawned and imports the script), or use DeployRecording"
        )

    def _read_answers(self) -> None:
        try:
            while self._conn.poll():
                self._answer(self._conn.recv())
        except (EOFError, OSError):
            pass  # the child is gone; is_alive() tells

    def _answer(self, message: tuple[str, Any]) -> None:
        kind, value = message
        if kind == "written":
            done = int(value) - self._confirmed
            del self._unconfirmed[:done]
            self._confirmed = int(value)
        elif kind == "error":
            self._failure = f"the recording could not be written: {value}"

    def _wait_for_child(self) -> None:
        while True:
            if self._conn.poll(0.2):
                kind, value = self._conn.recv()
                if kind == "closed":
                    break
                self._answer((kind, value))
                if kind == "error":
                    break
            elif not self._proc.is_alive():
                self._read_answers()
                break
        self._proc.join(timeout=30)

    def _ended(self) -> str:
        self._proc.join(timeout=5)
        return f"the recording process ended ({_exit_description(self._proc)})"

    def _fail(self, reason: str) -> None:
        if self._failure is None:
            self._failure = reason

    def _take_over(self) -> None:
        """Finish the recording here: the child's confirmed episodes, then the rest."""
        if self._taken_over is not None:
            return
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join()
        if self._confirmed == 0:
            # Nothing confirmed: whatever the child began (even a half-made store) goes.
            shutil.rmtree(self.target.tmp, ignore_errors=True)
            self.target.tmp.mkdir(parents=True)
        else:
            keep_first_episodes(self.target.tmp, self._confirmed)
        recording = DeployRecording.resume(self.target)
        for episode in self._unconfirmed:
            recording.add_arrays(*episode)
        self._unconfirmed.clear()
        self._taken_over = recording


def _exit_description(proc: Any) -> str:
    code = proc.exitcode
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _serve(conn: Connection, target: RecordingTarget) -> None:
    """The child: write each episode it is given, confirm it, close when told."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # A reader thread empties the pipe at once, so the loop's send never waits for a write.
    inbox: queue.Queue[tuple[str, Any]] = queue.Queue()

    def receive() -> None:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                inbox.put(("parent_gone", None))
                return
            inbox.put(message)
            if message[0] in ("close", "discard"):
                return

    threading.Thread(target=receive, name="vqbet-recorder-inbox", daemon=True).start()
    recording = DeployRecording.resume(target)
    _tell(conn, ("ready", None))
    while True:
        kind, payload = inbox.get()
        try:
            if kind == "episode":
                recording.add_arrays(*payload)
                _tell(conn, ("written", recording.episodes))
            elif kind == "discard":
                recording.discard()
                _tell(conn, ("closed", None))
                return
            else:  # close, or the parent is gone: keep what was written
                path = recording.close()
                _tell(conn, ("closed", None if path is None else str(path)))
                return
        except Exception as exc:  # an OS refusal, a full disk: the parent takes over
            _tell(conn, ("error", _describe(exc)))
            return


def _describe(exc: Exception) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    return str(exc) or type(exc).__name__


def _tell(conn: Connection, message: tuple[str, Any]) -> None:
    # The parent may be gone; what is on disk stays valid either way.
    with contextlib.suppress(BrokenPipeError, OSError):
        conn.send(message)
