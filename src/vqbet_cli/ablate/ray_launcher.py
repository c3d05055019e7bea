"""`vqbet ablate --launcher ray`: a study's arms as tasks on a Ray cluster.

Each arm is one task that trains and evaluates it and writes its run directory and result
into the study's folder, as the arm would here; the study then reads the results back
and writes the same table. Every task runs torch on the same number of threads as an arm
here would (`threads`), so that it computes exactly the same numbers. Ray is an optional
extra (`pip install vqbet-cli[ray]`); on a cluster of several machines the study's folder
must be on a file system every node sees, and every node needs this package installed.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

from vqbet_cli.errors import UsageError
from vqbet_cli.signals import handlers_restored

if TYPE_CHECKING:
    from vqbet_cli.ablate.study import Launcher, Study


def _arm_task(study: Study, index: int, threads: int, cwd: str) -> None:
    """One arm, on a Ray worker: its result is kept in its folder. The study's paths are
    read from `cwd`, the folder the study was started in (a shared one on a cluster)."""
    import torch

    from vqbet_cli.ablate.study import run_arm

    os.chdir(cwd)
    torch.set_num_threads(threads)
    run_arm(study, index)


def ray_launcher(address: str | None, threads: int, announce: Any | None = None) -> Launcher:
    """A launcher that runs each wave of arms as Ray tasks of `threads` CPUs each, on the
    cluster at `address` (None: a Ray instance started here, with this machine's cores)."""
    try:
        import ray
    except ImportError as exc:
        raise UsageError(
            "--launcher ray needs Ray: pip install 'vqbet-cli[ray]' (or 'ray>=2.9')"
        ) from exc

    def launch(study: Study, wave: list[int]) -> None:
        if not ray.is_initialized():
            with handlers_restored():  # ray.init replaces the SIGTERM handler
                ray.init(
                    address=address,
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=False,
                )
        task = ray.remote(num_cpus=threads, max_retries=0)(_arm_task)
        arms = study.arms()

        def tell(index: int, doing: str) -> None:
            if announce:
                announce(index + 1, len(arms), *arms[index], doing)

        cwd = os.getcwd()
        pending = {task.remote(study, index, threads, cwd): index for index in wave}
        for index in wave:
            tell(index, "sent to Ray")
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(done[0])
            try:
                ray.get(done[0])
            except ray.exceptions.RayTaskError as exc:
                variant, seed = arms[index]
                raise UsageError(
                    f"arm {variant.label}, seed {seed} failed on Ray: {exc.cause}"
                ) from exc
            tell(index, "done")

    return launch


def shutdown() -> None:
    """Leave the Ray cluster (and stop the instance started here, if any)."""
    import sys

    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        ray.shutdown()
