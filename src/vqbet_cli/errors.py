"""The errors a user can cause, each with a clear message and its own exit code.

The command line turns any `VqbetError` into one line on stderr and its exit code;
anything else is a bug and is reported as an internal error.
"""

from __future__ import annotations


class VqbetError(Exception):
    """Base class: a problem the user can fix, reported without a traceback."""

    exit_code: int = 1


class UsageError(VqbetError):
    """Options that contradict each other or name nothing that exists."""

    exit_code = 2


class DataError(VqbetError):
    """A dataset that is missing, malformed, corrupt or holds invalid values."""

    exit_code = 3


class ArtifactError(VqbetError):
    """An artefact (run, model, archive) that is missing, corrupt or mismatched."""

    exit_code = 4


class OutputExistsError(VqbetError):
    """The output already exists and `--force` was not given."""

    exit_code = 5


class UnknownNameError(UsageError):
    """A name (environment, format, dataset) that the registry does not know."""

    def __init__(self, kind: str, name: str, known: list[str]) -> None:
        listing = ", ".join(sorted(known)) or "none"
        super().__init__(f"unknown {kind} '{name}' (known: {listing})")


class NetworkError(VqbetError):
    """A download that could not be completed."""

    exit_code = 6


class RobotError(VqbetError):
    """A robot that cannot be reached, is not ready, or stopped for safety."""

    exit_code = 7


class NotAvailableError(VqbetError):
    """A command of the tool's surface that this version does not implement yet."""

    exit_code = 69
