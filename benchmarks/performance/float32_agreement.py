"""Do batched and one-at-a-time float32 inference agree? (float64 makes them bit-identical;
float32, the default, rounds matrix products differently per batch shape and per backend.)

Two measurements on one zoo policy:

1. The same inputs through every path. Observation windows are taken from closed-loop
   episodes of the policy (float32, batched), each window gets one fixed set of uniforms,
   and its codes and action chunk are computed by: TorchScript at the evaluation's batch
   size (what `vqbet eval --batch B` runs), onnxruntime at batch 1 and TorchScript at batch
   1 (what `act()` runs under `--backend auto` / `torch`), and float64 at batch B. Reported:
   the share of windows whose codes equal the batched float32 ones, and the largest action
   difference.
2. The same episodes run batched (`--batch B`) and one at a time (`--batch 1`) in float32:
   each evaluation's main metrics with their 95% intervals.

    python benchmarks/performance/float32_agreement.py --policy zoo:pusht --env pusht \
        --episodes 100 --batch 50
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from typing import Any

import numpy as np
import torch

import vqbet_cli
from vqbet_cli.evaluate.rollouts import run_episodes
from vqbet_cli.evaluate.run import EvalOptions, evaluate_policy
from vqbet_cli.models.compiled import compile_for_inference
from vqbet_cli.timing.host import host_description


def windows_of(episodes: list[Any], window: int) -> np.ndarray:
    """Every step's observation window (the first observation repeated before the start,
    as the policy pads), (N, window, O) float32."""
    out = []
    for episode in episodes:
        obs = np.asarray(episode.obs, dtype=np.float32)
        padded = np.concatenate([np.repeat(obs[:1], window - 1, axis=0), obs])
        out += [padded[t : t + window] for t in range(len(obs))]
    return np.stack(out)


def run_graph(graph: Any, windows: np.ndarray, uniforms: np.ndarray, rows: int, dtype: Any,
              temperature: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Chunks and codes of every window, `rows` windows per call."""
    chunks, codes = [], []
    # Whole calls only: the graph's batch shape stays the one it was built for.
    usable = len(windows) - len(windows) % rows
    with torch.inference_mode():
        for start in range(0, usable, rows):
            obs = torch.from_numpy(windows[start : start + rows]).to(dtype)
            u = torch.from_numpy(uniforms[start : start + rows]).to(dtype)
            c, k = graph(obs, u, temperature.to(dtype))
            chunks.append(c.double().numpy())
            codes.append(k.numpy())
    return np.concatenate(chunks), np.concatenate(codes)


def same_inputs(name: str, env: str, episodes: int, batch: int, seed: int) -> dict[str, Any]:
    policy = vqbet_cli.load_policy(name, backend="torch")
    if policy.goal_window:
        raise SystemExit("goal-conditioned policies are not measured here")
    seeds = list(range(seed, seed + episodes))
    ran = run_episodes(policy, env, seeds, batch_size=batch, record=("obs",))
    windows = windows_of(ran, policy.obs_window)
    uniforms = np.random.default_rng(0).random((len(windows), policy.n_random))
    temperature = torch.tensor(policy.sampling.temperature)
    paths = {
        "torch_float32_batch": ("torch", torch.float32, batch),
        "onnxruntime_float32_batch1": ("onnxruntime", torch.float32, 1),
        "torch_float32_batch1": ("torch", torch.float32, 1),
        "torch_float64_batch": ("torch", torch.float64, batch),
    }
    results: dict[str, Any] = {}
    for label, (backend, dtype, rows) in paths.items():
        dtype_name = str(dtype).removeprefix("torch.")
        model = vqbet_cli.load_policy(name, dtype=dtype_name, backend="torch").model
        example = (
            torch.from_numpy(windows[:rows]).to(dtype),
            torch.from_numpy(uniforms[:rows]).to(dtype),
            temperature.to(dtype),
        )
        graph = compile_for_inference(model.sampling_graph(), example, backend=backend)
        results[label] = run_graph(graph, windows, uniforms, rows, dtype, temperature)
    n = min(len(c) for c, _ in results.values())
    ref_chunks, ref_codes = results["torch_float32_batch"]
    report: dict[str, Any] = {"windows": n}
    for label, (chunks, codes) in results.items():
        if label == "torch_float32_batch":
            continue
        equal = (codes[:n] == ref_codes[:n]).all(axis=1)
        same = equal[:, None, None]
        report[label] = {
            "codes_equal_share": float(equal.mean()),
            "max_action_diff_where_codes_equal": float(
                np.abs(np.where(same, chunks[:n] - ref_chunks[:n], 0.0)).max()
            ),
        }
    return report


def batched_against_sequential(
    name: str, env: str, episodes: int, batch: int, seed: int
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for rows in (batch, 1):
        policy = vqbet_cli.load_policy(name)  # the defaults: float32, backend auto
        start = time.perf_counter()
        result = evaluate_policy(policy, env, EvalOptions(episodes, seed=seed, batch=rows))
        metrics = result.metrics
        keep = {k: v for k, v in metrics.items() if isinstance(v, dict) and "ci95_low" in v}
        out[f"batch{rows}"] = {
            "backend": metrics["inference_backend"],
            "wall_s": round(time.perf_counter() - start, 1),
            **keep,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", default="zoo:pusht")
    parser.add_argument("--env", default="pusht")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--batch", type=int, default=50)
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    report = {
        "policy": args.policy,
        "env": args.env,
        "episodes": args.episodes,
        "batch": args.batch,
        "seed0": args.seed,
        "threads": args.threads,
        "host": host_description(torch.device("cpu")),
        "python": platform.python_version(),
        "same_inputs": same_inputs(args.policy, args.env, args.episodes, args.batch, args.seed),
        "evaluations": batched_against_sequential(
            args.policy, args.env, args.episodes, args.batch, args.seed
        ),
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
