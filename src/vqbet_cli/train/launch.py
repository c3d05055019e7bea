"""`vqbet train --nproc N`: the same command on N processes of this machine, started by
torch's elastic launcher (what `torchrun --standalone` runs), each joining the process
group from the environment the launcher gives it (distributed.py)."""

from __future__ import annotations

import logging
import os
import sys
import uuid

from vqbet_cli.errors import UsageError
from vqbet_cli.signals import handlers_restored

# The launcher's own log lines (rendezvous, "closing signal") say nothing a user needs:
# a process that fails prints its own error line.
LAUNCHER_LOGGER = "torch.distributed.elastic"


def threads_per_process(nproc: int, threads: int | None) -> int:
    """torch threads for each of `nproc` processes: the user's, else the cores shared out."""
    if threads is not None:
        return threads
    return max(1, (os.cpu_count() or 1) // nproc)


def launch_processes(nproc: int, argv: list[str]) -> int:
    """Run `vqbet <argv>` on `nproc` local processes; the exit code of the first that
    failed (0 when all finished). Ctrl-C stops them all and is raised here."""
    from torch.distributed.elastic.multiprocessing.api import SignalException
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    from vqbet_cli.distributed import launched_world

    if launched_world().distributed:
        raise UsageError("--nproc: this command already runs under torchrun; leave --nproc out")
    logging.getLogger(LAUNCHER_LOGGER).setLevel(logging.CRITICAL)
    config = LaunchConfig(
        min_nodes=1,
        max_nodes=1,
        nproc_per_node=nproc,
        run_id=uuid.uuid4().hex,
        rdzv_backend="c10d",
        rdzv_endpoint="127.0.0.1:0",  # a free port
        max_restarts=0,
        monitor_interval=0.5,
        start_method="spawn",
    )
    try:
        with handlers_restored():  # the launcher installs its own for its run
            elastic_launch(config, sys.executable)("-m", "vqbet_cli", *argv)
    except ChildFailedError as exc:
        _, failure = exc.get_first_failure()
        return failure.exitcode if failure.exitcode > 0 else 1
    except SignalException as exc:
        raise KeyboardInterrupt("interrupted") from exc
    return 0
