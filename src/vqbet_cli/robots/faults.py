"""Faults injected on a schedule into a simulated robot, to rehearse what goes wrong on
hardware: the `faults:` option of `sim:<env>` (docs/deploy.md, "Rehearsing faults").

Each fault happens at one reading of the run, counted from 0 over all episodes:
- `raise`: the driver raises while reading the robot (`during: read`) or while sending the
  command that follows (`during: send`);
- `stall`: the reading takes `seconds` (longer than the watchdog timeout, to test it);
- `drop_frames`: this and the next `count - 1` readings repeat the last one (a camera or a
  bus dropping frames);
- `nan`: the reading holds NaN;
- `runstop`: the runstop is pressed after the reading and before its command, and released
  after `count` commands were refused;
- `sigterm`: this process gets SIGTERM (a scheduler or `kill` stopping the deployment);
- `sigkill`: this process is killed with SIGKILL (nothing of it can react; the recording's
  child closes the store with the episodes it was given);
- `kill_recorder`: the child process writing the recording is killed with SIGKILL.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from typing import Any

from vqbet_cli.errors import UsageError

FAULT_KINDS = (
    "raise",
    "stall",
    "drop_frames",
    "nan",
    "runstop",
    "sigterm",
    "sigkill",
    "kill_recorder",
)
_FIELDS = {"kind", "at", "seconds", "count", "during"}


class InjectedFault(RuntimeError):
    """What a driver raises when told to fail (as a driver's own exception would)."""


@dataclass(frozen=True)
class Fault:
    kind: str
    at: int  # the reading of the run at which it happens (0-based)
    seconds: float = 1.0  # stall
    count: int = 1  # drop_frames: readings repeated; runstop: commands refused
    during: str = "read"  # raise: read or send


def parse_faults(raw: Any) -> list[Fault]:
    """The `faults:` option: a list of mappings with `kind` and `at`; bad entries refused."""
    if not isinstance(raw, list):
        raise UsageError("sim option 'faults' must be a list of {kind, at, ...} entries")
    faults = []
    for number, entry in enumerate(raw, start=1):
        where = f"sim fault {number}"
        if not isinstance(entry, dict) or "kind" not in entry or "at" not in entry:
            raise UsageError(f"{where}: needs 'kind' and 'at'")
        unknown = set(entry) - _FIELDS
        if unknown:
            raise UsageError(f"{where}: unknown fields {sorted(unknown)}")
        if entry["kind"] not in FAULT_KINDS:
            raise UsageError(
                f"{where}: unknown kind '{entry['kind']}' (known: {', '.join(FAULT_KINDS)})"
            )
        try:
            fault = Fault(
                kind=str(entry["kind"]),
                at=int(entry["at"]),
                seconds=float(entry.get("seconds", 1.0)),
                count=int(entry.get("count", 1)),
                during=str(entry.get("during", "read")),
            )
        except (TypeError, ValueError) as exc:
            raise UsageError(f"{where}: {exc}") from None
        if fault.at < 0 or fault.seconds < 0 or fault.count < 1:
            raise UsageError(f"{where}: needs at >= 0, seconds >= 0 and count >= 1")
        if fault.during not in ("read", "send"):
            raise UsageError(f"{where}: 'during' must be read or send")
        faults.append(fault)
    return faults


class FaultSchedule:
    """Tells a simulated driver, reading by reading, what is to go wrong."""

    def __init__(self, faults: list[Fault]) -> None:
        self.faults = sorted(faults, key=lambda f: f.at)
        self.readings = 0  # taken so far in the run
        self.drops_left = 0
        self.refusals_left = 0
        self.raise_on_send = False
        self.log: list[tuple[int, str]] = []  # (reading, kind) of every fault that happened

    def before_reading(self) -> bool:
        """Run the faults due at this reading; True if the reading must hold NaN."""
        index = self.readings
        self.readings += 1
        poison = False
        for fault in (f for f in self.faults if f.at == index):
            self.log.append((index, fault.kind))
            if fault.kind == "raise" and fault.during == "read":
                raise InjectedFault(f"injected fault at reading {index}")
            if fault.kind == "raise":
                self.raise_on_send = True
            elif fault.kind == "stall":
                time.sleep(fault.seconds)
            elif fault.kind == "drop_frames":
                self.drops_left = fault.count
            elif fault.kind == "nan":
                poison = True
            elif fault.kind == "runstop":
                self.refusals_left = fault.count
            elif fault.kind == "sigterm":
                os.kill(os.getpid(), signal.SIGTERM)
            elif fault.kind == "sigkill":
                os.kill(os.getpid(), signal.SIGKILL)
            elif fault.kind == "kill_recorder":
                kill_recorder()
        return poison

    def drop_this_reading(self) -> bool:
        if self.drops_left > 0:
            self.drops_left -= 1
            return True
        return False

    def runstop_engaged(self) -> bool:
        """Asked right before each command: True (and one refusal used) while pressed."""
        if self.refusals_left > 0:
            self.refusals_left -= 1
            return True
        return False

    def before_send(self) -> None:
        if self.raise_on_send:
            self.raise_on_send = False
            raise InjectedFault(f"injected fault sending after reading {self.readings - 1}")


def kill_recorder() -> None:
    """SIGKILL the recording's child process and wait until it is gone."""
    import multiprocessing

    from vqbet_cli.robots.recorder import RECORDER_NAME

    for child in multiprocessing.active_children():
        if child.name == RECORDER_NAME and child.pid is not None:
            os.kill(child.pid, signal.SIGKILL)
            child.join(timeout=5)
