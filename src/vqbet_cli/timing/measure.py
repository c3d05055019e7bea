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


def policy_observations(policy: Any, count: int) -> list[Any]:
    """`count` observations a policy reads, one per step: vectors at its normaliser's scale,
    or for a policy over named parts, random frames of its cameras' size (the encoder's
    cost does not depend on what they show) and state parts at their normaliser's scale."""
    encoder = getattr(policy, "encoder", None)
    if encoder is None:
        return list(observations(policy.obs_dim, count, obs_scale(policy.model)))
    rng = np.random.default_rng(0)
    height, width = encoder.images.config.image_size
    norm = encoder.state_normalizer
    scale = norm.mean.double().cpu().numpy(), norm.std.double().cpu().numpy()
    states = observations(encoder.state_dim, count, scale)
    steps = []
    for state in states:
        step = {
            c: rng.integers(0, 256, (height, width, 3), dtype=np.uint8) for c in encoder.cameras
        }
        # The whole state under the first state key (the encoder concatenates them all).
        for index, key in enumerate(encoder.state_keys):
            step[key] = state if index == 0 else np.zeros(0, dtype=np.float32)
        steps.append(step)
    return steps


def batch_of(steps: list[Any]) -> Any:
    """One batch (rows = steps) of what `policy_observations` gives."""
    from vqbet_cli import observations as batches

    return batches.stack(steps)


def obs_scale(model: torch.nn.Module) -> tuple[np.ndarray, np.ndarray] | None:
    """The model's observation normaliser statistics (mean, std), or None without one."""
    norm = getattr(model, "obs_normalizer", None)
    if norm is None:
        return None
    return norm.mean.detach().double().cpu().numpy(), norm.std.detach().double().cpu().numpy()


def command_goals(policy: Any) -> None:
    """A goal-conditioned policy's rows given a goal (plausible observations: timing does
    not depend on which goal); nothing for an unconditioned one."""
    if getattr(policy, "goal_window", 0):
        scale = obs_scale(policy.model)
        policy.set_goals(observations(policy.obs_dim, policy.batch_size, scale))


def batch_throughput(policy: Any) -> float:
    """`act_batch` actions/s at batch `BATCH` (the median call); resets the policy to it."""
    batch = batch_of(policy_observations(policy, BATCH))
    policy.reset(BATCH)
    command_goals(policy)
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
    model = policy.model
    if policy.encoder is not None:  # trained end to end, the encoder with the model
        from vqbet_cli.models.observed import EncodedModel

        model = EncodedModel(policy.encoder, policy.model)
    if policy.device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(policy.device)
        samples_per_s = _train_steps(model, policy.device, precision)
        peak_mb = torch.cuda.max_memory_allocated(policy.device) / 2**20
    else:
        start_kb = _status_kb("VmRSS") or _max_resident_kb()
        samples_per_s, peak_kb = _peak_resident_kb(
            lambda: _train_steps(model, policy.device, precision)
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
    h, n, a = model.obs_window, model.chunk, model.action_dim  # chunks for the h positions
    obs = _training_windows(model, generator, device)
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


def _training_windows(model: Any, generator: torch.Generator, device: torch.device) -> Any:
    """A batch of random observation windows of the model's shapes; over named parts,
    `FrameWindows` whose frames are all distinct (windows that share no step: the most
    encoder work a batch can ask for)."""
    h = model.obs_window
    encoder = getattr(model, "encoder", None)
    if encoder is None:  # a goal-conditioned model's windows begin with the goal's tokens
        tokens = model.tokens
        return torch.randn(TRAIN_BATCH, tokens, model.obs_dim, generator=generator).to(device)
    from vqbet_cli.models.observed import FrameWindows

    height, width = encoder.images.config.image_size
    frames = {
        camera: torch.randint(
            0, 256, (TRAIN_BATCH * h, height, width, 3), generator=generator, dtype=torch.uint8
        ).to(device)
        for camera in encoder.cameras
    }
    index = torch.arange(TRAIN_BATCH * h, device=device).view(TRAIN_BATCH, h)
    state = torch.randn(TRAIN_BATCH, h, encoder.state_dim, generator=generator).to(device)
    return FrameWindows(frames, index, state)


def parameter_count(model: torch.nn.Module) -> int:
    """Trainable and frozen parameters of the model and the modules inference uses."""
    modules = [model, *getattr(model, "inference_modules", list)()]
    if getattr(model, "encoder", None) is not None:
        modules.append(model.encoder)
    return sum(p.numel() for module in modules for p in module.parameters())


if __name__ == "__main__":
    import json
    import sys

    path, name, dev, n_threads, steps, precision = sys.argv[1:7]
    print(
        json.dumps(_measure_training_here(path, name, dev, int(n_threads), int(steps), precision))
    )
