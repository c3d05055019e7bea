"""SIGTERM as Ctrl-C: a command stopped by it leaves a checkpoint at the step reached and one
error line; forked workers still die of it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml


def test_sigterm_during_training_leaves_a_checkpoint_at_the_step_reached(
    tmp_path: Path, tiny_data: Path, tiny_config: Path
) -> None:
    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["train"].update(steps=100000, checkpoint_every=100000, log_every=5)
    config = tmp_path / "long.yaml"
    config.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    command = [sys.executable, "-m", "vqbet_cli", "train", "--stage", "gpt", "--method", "bc"]
    command += ["--data", str(tiny_data), "--run", str(run), "--config", str(config)]
    # An explicit thread count: on a busy machine the default adds a note to stderr.
    command += ["--threads", "1"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    log = run / "policy" / "log.jsonl"
    deadline = time.monotonic() + 120
    while not (log.exists() and log.read_text().count("\n") >= 2):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "training logged nothing"
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert stderr.decode().strip().splitlines() == ["error: interrupted"]
    (checkpoint,) = (run / "policy" / "checkpoints").iterdir()
    step = json.loads((checkpoint / "state.json").read_text())["step"]
    assert 10 <= step < 100000  # written by the interrupt, not by the schedule
    assert not (run / "policy" / "manifest.json").exists()  # no policy claimed finished


def _terminate_self() -> None:
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)  # not reached: the signal ends the worker


def test_forked_workers_keep_the_default_sigterm() -> None:
    import multiprocessing

    from vqbet_cli.signals import sigterm_as_interrupt

    with sigterm_as_interrupt():
        worker = multiprocessing.get_context("fork").Process(target=_terminate_self)
        worker.start()
        worker.join(timeout=30)
        assert worker.exitcode == -signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_handlers_a_library_installs_inside_the_block_are_undone() -> None:
    import signal

    from vqbet_cli.signals import handlers_restored, sigterm_as_interrupt

    with sigterm_as_interrupt():
        ours = signal.getsignal(signal.SIGTERM)
        with handlers_restored():
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # as Ray's init does
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        assert signal.getsignal(signal.SIGTERM) is ours
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
