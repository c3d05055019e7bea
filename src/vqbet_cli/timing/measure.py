"""Speed and memory of one policy model: what `vqbet benchmark` reports for each method.

Latency, the whole `Policy.act()` at batch 1, is timed in `timing/latency.py` (every method
in interleaved blocks) with the loop here. Also here: throughput (`act_batch` at batch 64),
training speed (forward, backward and an AdamW step on batches of random windows, run in a
child process so that its peak memory can be read on its own) and the parameter count.
"""

from __future__ import annotations

import copy
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vqbet_cli.train.precision import autocast

WARMUP = 50
LATENCY_CALLS = 500
BLOCKS = 10  # every method's latency is timed in this many interleaved rounds
BATCH = 64
BATCH_CALLS = 50
TRAIN_BATCH = 256
TRAIN_STEPS = 20


def time_calls(call: Callable[[], Any], calls: int, warmup: int = WARMUP) -> list[float]:
    """Seconds of each of `calls` calls of `call`, after `warmup` untimed ones."""
    for _ in range(warmup):
        call()
    seconds = []
    for _ in range(calls):
        start = time.perf_counter()
        call()
        seconds.append(time.perf_counter() - start)
    return seconds


def observations(
    obs_dim: int, count: int, scale: tuple[np.ndarray, np.ndarray] | None = None
) -> np.ndarray:
    """A fixed sequence of plausible observations: the model's own normaliser statistics
    when it has them, so the network sees values in its usual range."""
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((count, obs_dim))
    if scale is None:
        return noise.astype(np.float32)
    mean, std = scale
    return (mean + std * noise).astype(np.float32)


def obs_scale(model: torch.nn.Module) -> tuple[np.ndarray, np.ndarray] | None:
    """The model's observation normaliser statistics (mean, std), or None without one."""
    norm = getattr(model, "obs_normalizer", None)
    if norm is None:
        return None
    return norm.mean.detach().double().cpu().numpy(), norm.std.detach().double().cpu().numpy()


def batch_throughput(policy: Any) -> float:
    """`act_batch` actions/s at batch `BATCH` (the median call); resets the policy to it."""
    batch = observations(policy.obs_dim, BATCH, obs_scale(policy.model))
    policy.reset(BATCH)
    with torch.inference_mode():
        seconds = time_calls(lambda: policy.act_batch(batch), BATCH_CALLS, warmup=5)
    return BATCH / float(np.median(seconds))


def training_speed(
    policy_path: str,
    method: str,
    device: str,
    threads: int | None,
    diffusion_steps: int,
    precision: str = "fp32",
) -> dict[str, float]:
    """Training samples/s and the peak resident memory training adds (MB), measured in a
    fresh child process that builds the same model (on CUDA: torch's peak allocation).

    A child started from scratch, not forked: forking after torch has started its thread
    pool can deadlock the child."""
    import json
    import subprocess
    import sys

    args = [policy_path, method, device, str(threads or 0), str(diffusion_steps), precision]
    done = subprocess.run(
        [sys.executable, "-m", "vqbet_cli.timing.measure", *args],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"the training measurement of {method} failed: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _measure_training_here(
    policy_path: str, method: str, device: str, threads: int, diffusion_steps: int, precision: str
) -> dict[str, float]:
    from vqbet_cli.timing.subjects import subject_policy

    if threads:
        torch.set_num_threads(threads)
    policy = subject_policy(policy_path, method, device, diffusion_steps)
    if policy.device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(policy.device)
        samples_per_s = _train_steps(policy.model, policy.device, precision)
        peak_mb = torch.cuda.max_memory_allocated(policy.device) / 2**20
    else:
        start_kb = _status_kb("VmRSS") or _max_resident_kb()
        samples_per_s, peak_kb = _peak_resident_kb(
            lambda: _train_steps(policy.model, policy.device, precision)
        )
        peak_mb = max(0.0, peak_kb - start_kb) / 1024
    return {"train_samples_per_s": samples_per_s, "train_peak_mb": peak_mb}


def _peak_resident_kb(work: Callable[[], float]) -> tuple[float, float]:
    """`work()`'s result and the peak resident memory (kB) while it ran.

    Linux's VmHWM, reset just before: `ru_maxrss` would not do, because it keeps the peak
    of the memory image the child was forked from, i.e. the whole benchmark process."""
    try:
        Path("/proc/self/clear_refs").write_text("5")  # "5" resets the peak to the current
        reset = True
    except OSError:
        reset = False
    result = work()
    peak = _status_kb("VmHWM") if reset else None
    return result, _max_resident_kb() if peak is None else peak


def _max_resident_kb() -> float:
    """The process's peak resident memory so far (kB), where there is no /proc (macOS)."""
    peak = float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return peak / 1024 if sys.platform == "darwin" else peak  # bytes there, kB on Linux


def _status_kb(field: str) -> float | None:
    """A memory field of /proc/self/status in kB, None where there is no such file."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith(f"{field}:"):
                    return float(line.split()[1])
    except OSError:
        pass
    return None


def _train_steps(model: torch.nn.Module, device: torch.device, precision: str) -> float:
    """Samples/s of forward + backward + AdamW over random windows of the model's shapes."""
    # The policy's copy is frozen for inference; its own parameters train again here (the
    # modules inference uses beside it, such as VQ-BeT's tokenizer, stay frozen).
    model = copy.deepcopy(model).to(device, torch.float32).train().requires_grad_(True)
    for module in getattr(model, "inference_modules", list)():
        module.to(device, torch.float32)
    generator = torch.Generator().manual_seed(0)
    h, n, a = model.obs_window, model.chunk, model.action_dim
    obs = torch.randn(TRAIN_BATCH, h, model.obs_dim, generator=generator).to(device)
    chunks = torch.randn(TRAIN_BATCH, h, n, a, generator=generator).to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=1e-4)
    # As `vqbet train` does: what the frozen parts make of the targets, computed once.
    fixed = {
        name: value.view(*chunks.shape[:2], *value.shape[1:])
        for name, value in model.fixed_targets(chunks.flatten(0, 1)).items()
    }

    def step() -> None:
        optimizer.zero_grad(set_to_none=True)
        with autocast(precision, device):
            loss, _ = model.loss(obs, chunks, **fixed)
        loss.backward()
        optimizer.step()

    for _ in range(3):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    start = time.perf_counter()
    for _ in range(TRAIN_STEPS):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return TRAIN_STEPS * TRAIN_BATCH / (time.perf_counter() - start)


def parameter_count(model: torch.nn.Module) -> int:
    """Trainable and frozen parameters of the model and the modules inference uses."""
    modules = [model, *getattr(model, "inference_modules", list)()]
    return sum(p.numel() for module in modules for p in module.parameters())


if __name__ == "__main__":
    import json
    import sys

    path, name, dev, n_threads, steps, precision = sys.argv[1:7]
    print(
        json.dumps(_measure_training_here(path, name, dev, int(n_threads), int(steps), precision))
    )
