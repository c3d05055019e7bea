"""A watchdog thread: stops the robot when the control loop stops beating.

The loop beats before reading the robot and after the policy answers; a policy or driver
call that stalls longer than the timeout makes the watchdog stop the robot from its own
thread, while the stalled call is still running.

The watchdog guards only the time in which a command may be live: the loop arms it when an
episode's first step begins and disarms it once the robot has been stopped at the episode's
end, so the work between episodes (writing the recording, resetting a scene) can take as
long as it needs without being mistaken for a stall.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class Watchdog:
    def __init__(self, timeout_s: float, on_fire: Callable[[], None]) -> None:
        if timeout_s <= 0:
            raise ValueError("the watchdog timeout must be > 0")
        self.timeout_s = timeout_s
        self._on_fire = on_fire
        self._last = time.monotonic()
        self._armed = False
        # Arming and the decision to fire take this lock, so that once `disarm` returns the
        # watchdog cannot fire on a stall it saw just before.
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="vqbet-watchdog", daemon=True)
        self.fired = False
        self.stalled_s = 0.0  # how long the loop had been silent when it fired
        self.error: Exception | None = None  # raised by on_fire, if it failed

    def beat(self) -> None:
        self._last = time.monotonic()

    def arm(self) -> None:
        """Guard from now on: a command may be live until `disarm`."""
        with self._lock:
            self.beat()
            self._armed = True

    def disarm(self) -> None:
        """The robot is stopped: silence is no stall until the next `arm`."""
        with self._lock:
            self._armed = False

    @property
    def armed(self) -> bool:
        return self._armed

    def start(self) -> Watchdog:
        self.beat()
        self._thread.start()
        return self

    def close(self) -> None:
        self._done.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)

    def _watch(self) -> None:
        poll = min(0.05, self.timeout_s / 4)
        while not self._done.wait(poll):
            with self._lock:
                silent = time.monotonic() - self._last
                if not (self._armed and silent > self.timeout_s and not self.fired):
                    continue
                self.fired = True
                self.stalled_s = silent
            try:
                self._on_fire()
            except Exception as exc:  # reported by the loop; the thread must not die
                self.error = exc

    def __enter__(self) -> Watchdog:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
