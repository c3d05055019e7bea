"""What machine a benchmark ran on: timings mean little without it (the same code ran 1.6x
to 4.5x slower per step on an AVX2-only AMD host than on an AVX-512 Intel one)."""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Any

import torch

from vqbet_cli.cpu_load import tasks_running_elsewhere, usable_cores


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name: Linux's /proc/cpuinfo, else what `platform` reports."""
    try:
        for line in cpuinfo.read_text(errors="replace").splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def host_description(device: torch.device) -> dict[str, Any]:
    """The CPU, its vector capability as torch uses it, the cores the process may use, how
    many other tasks are running on them now, the torch version, and on CUDA the GPU's name."""
    host: dict[str, Any] = {
        "cpu": cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cores": usable_cores(),
        # Other work on the cores at this call: a busy machine's timings mean less.
        "tasks_running_elsewhere": tasks_running_elsewhere(),
        "torch": torch.__version__,
    }
    if device.type == "cuda":
        host["gpu"] = torch.cuda.get_device_name(device)
    return host
