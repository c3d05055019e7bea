"""VQ-BeT's traced sampling graph on CUDA against the CPU: the same codes and actions?

Loads a policy twice (CPU and CUDA, both fast, both in --dtype), feeds both the same
observations step by step (the zoo model's own data windows are not needed: observations
are drawn around the data's mean, `observation`), and prints the share of steps whose
sampled codes agree and the largest action difference. Needs a CUDA device.

    python benchmarks/gpu/sampling_codes.py [--policy zoo:pusht] [--steps 200] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch


def observation(policy: object, rng: np.random.Generator) -> np.ndarray:
    """An observation around the training data's: its normaliser's mean, plus noise of
    its spread (what a policy sees in its environment, without the environment)."""
    normalizer = policy.model.obs_normalizer  # type: ignore[attr-defined]
    mean = normalizer.mean.double().cpu().numpy()
    std = normalizer.std.double().cpu().numpy()
    return (mean + std * rng.normal(0.0, 0.5, mean.shape)).astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="zoo:pusht")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--dtype", default="float32")
    parser.add_argument("--json", action="store_true")
    options = parser.parse_args()
    if not torch.cuda.is_available():
        raise SystemExit("error: no CUDA device on this machine")
    from vqbet_cli.artifacts.loader import load_policy

    cpu = load_policy(options.policy, device="cpu", dtype=options.dtype)
    gpu = load_policy(options.policy, device="cuda", dtype=options.dtype)
    rng = np.random.default_rng(0)
    agree, worst = 0, 0.0
    cpu.reset()
    gpu.reset()
    for _ in range(options.steps):
        obs = observation(cpu, rng)
        a, b = cpu.act(obs), gpu.act(obs)
        codes_equal = np.array_equal(cpu.last_codes, gpu.last_codes)
        agree += int(codes_equal)
        if codes_equal:
            worst = max(worst, float(np.abs(np.asarray(a) - np.asarray(b)).max()))
    result = {
        "policy": options.policy,
        "dtype": options.dtype,
        "steps": options.steps,
        "codes_equal_share": agree / options.steps,
        "max_action_difference_where_codes_equal": worst,
        "gpu": torch.cuda.get_device_name(0),
    }
    print(json.dumps(result, indent=1) if options.json else result)


if __name__ == "__main__":
    main()
