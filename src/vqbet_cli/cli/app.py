"""The `vqbet` command: mounts one module per command group and maps errors to exit codes.

Only typer and rich are imported here; each command imports what it needs in its body,
so `vqbet --help` stays fast.
"""

from __future__ import annotations

import os
import sys
import traceback

import typer

from vqbet_cli import __version__
from vqbet_cli.cli import (
    ablate,
    benchmark,
    data,
    deploy,
    evaluate,
    quickstart,
    rollout,
    tokenize,
    train,
    zoo,
)
from vqbet_cli.cli.helptext import reflow_app
from vqbet_cli.errors import VqbetError

INTERNAL_ERROR = 70
SYSTEM_IO_ERROR = 74  # sysexits' EX_IOERR
INTERRUPTED = 130

app = typer.Typer(
    name="vqbet",
    help=(
        "VQ-BeT: behaviour generation with latent actions.\n\n"
        "Datasets, the residual-VQ action tokenizer, the GPT policy, evaluation and "
        "deployment from one command line.\n\n"
        "Example: vqbet data inspect ../shared/data/pusht/pusht_cchi_v7_replay.zarr"
    ),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(data.app, name="data")
app.add_typer(zoo.app, name="zoo")
for module in (tokenize, train, evaluate, rollout, ablate, benchmark, deploy, quickstart):
    module.register(app)
reflow_app(app)


def _version(value: bool) -> None:
    if value:
        sys.stdout.write(f"vqbet {__version__}\n")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """VQ-BeT: behaviour generation with latent actions."""


def _fail(message: str, code: int) -> int:
    # One line on stderr, whatever the terminal width.
    sys.stderr.write(f"error: {' '.join(message.split())}\n")
    return code


def _refusal(exc: OSError, argv: list[str]) -> str:
    """The place and the reason of a refused read or write, never a bare reason."""
    from vqbet_cli.artifacts.files import WRITE_ERRNOS, copy_refusal

    exc = copy_refusal(exc) or exc
    reason = exc.strerror or (str(exc.args[0]) if exc.args else type(exc).__name__)
    # A copy that fills the disk names its source first and the file written second.
    if exc.filename2 is not None and exc.errno in WRITE_ERRNOS:
        return f"{exc.filename2}: {reason}"
    if exc.filename is not None:
        return f"{exc.filename}: {reason}"
    # Nothing named the file (a bug of ours, or a library's write): name the command.
    return (
        f"{reason} (while running `{_command_name(argv)}`; the system named no file, "
        "set VQBET_DEBUG=1 for the traceback)"
    )


def _command_name(argv: list[str]) -> str:
    """`vqbet` and the (sub)command words of `argv`, without its options and arguments."""
    words = ["vqbet"]
    command = typer.main.get_command(app)
    for word in argv:
        sub = getattr(command, "commands", {}).get(word)
        if sub is None:
            break
        words.append(word)
        command = sub
    return " ".join(words)


def run(argv: list[str] | None = None) -> int:
    """Run the command line and return its exit code (no sys.exit, for tests and embedding)."""
    try:
        result = app(args=argv, prog_name="vqbet", standalone_mode=False)
        code = int(result) if isinstance(result, int) else 0
        # typer turns Ctrl-C into a silent 130 when it does not own the exit.
        return _fail("interrupted", INTERRUPTED) if code == INTERRUPTED else code
    except VqbetError as exc:
        return _fail(str(exc), exc.exit_code)
    except typer.Exit as exc:
        return int(exc.exit_code)
    except typer.Abort:
        return _fail("interrupted", INTERRUPTED)
    except typer.TyperException as exc:  # option parsing: typer's own (vendored click) errors
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        code = int(getattr(exc, "exit_code", 2))
        # A group called without its command has printed its help: no error line to add.
        return _fail(message, code) if message.strip() else code
    except KeyboardInterrupt as exc:
        return _fail(str(exc) or "interrupted", INTERRUPTED)
    except OSError as exc:  # the system refused a read or write: a full disk, permissions
        if os.environ.get("VQBET_DEBUG"):
            traceback.print_exc()
        return _fail(_refusal(exc, sys.argv[1:] if argv is None else argv), SYSTEM_IO_ERROR)
    except Exception as exc:  # a bug: still one line, with a way to get the details
        if os.environ.get("VQBET_DEBUG"):
            traceback.print_exc()
        return _fail(
            f"internal error: {type(exc).__name__}: {exc} (set VQBET_DEBUG=1 for the traceback)",
            INTERNAL_ERROR,
        )


def main() -> None:
    from vqbet_cli.signals import sigterm_as_interrupt

    with sigterm_as_interrupt():
        code = run(sys.argv[1:])
    sys.exit(code)
