"""Where one policy training step goes at the PushT configuration, and what the optimiser's
implementation costs.

Builds zoo:pusht's VQ-BeT (the PushT recipe's shapes) for training, as `vqbet benchmark`
does, and on batches of 256 random windows:

1. profiles steps of forward, backward and AdamW with torch.profiler: the operators with the
   largest share of the step's CPU time (self time);
2. times the step with each AdamW implementation torch has on the CPU: `for-loop` (one
   parameter at a time, torch's CPU default and what `vqbet train` ran until the fused one
   was adopted), `foreach` (lists of tensors per operation) and `fused` (one kernel), in
   alternating rounds so that a drift of the host's speed falls on all alike. Prints the
   median samples/s of each and their ratio to for-loop.

    python benchmarks/performance/train_step.py [--threads 2] [--rounds 5] [--steps 20]
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time
from collections.abc import Callable

import torch

from vqbet_cli import load_policy
from vqbet_cli.timing.host import host_description
from vqbet_cli.timing.measure import TRAIN_BATCH
from vqbet_cli.train.stages import policy_optimizer

IMPLEMENTATIONS = {
    "for-loop": {"foreach": False, "fused": False},
    "foreach": {"foreach": True, "fused": False},
    "fused": {"fused": True},
}


def training_step(model: torch.nn.Module, options: dict[str, bool]) -> Callable[[], None]:
    """One step of forward, backward and AdamW (the training recipe's parameter groups and
    hyper-parameters, with this implementation) on fixed random windows."""
    generator = torch.Generator().manual_seed(0)
    h, n, a = model.obs_window, model.chunk, model.action_dim
    obs = torch.randn(TRAIN_BATCH, h, model.obs_dim, generator=generator)
    chunks = torch.randn(TRAIN_BATCH, h, n, a, generator=generator)
    fixed = {
        name: value.view(*chunks.shape[:2], *value.shape[1:])
        for name, value in model.fixed_targets(chunks.flatten(0, 1)).items()
    }
    optimizer = policy_optimizer(model, 3e-4, 2e-4, **options)

    def step() -> None:
        optimizer.zero_grad(set_to_none=True)
        loss, _ = model.loss(obs, chunks, **fixed)
        loss.backward()
        optimizer.step()

    return step


def profile(step: Callable[[], None], steps: int) -> list[dict[str, float]]:
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    top = sorted(events, key=lambda e: e.self_cpu_time_total, reverse=True)[:12]
    return [
        {"op": e.key, "share": round(e.self_cpu_time_total / total, 3), "calls": e.count // steps}
        for e in top
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="zoo:pusht")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20, help="steps per round and variant")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    base = load_policy(args.policy, dtype="float32").model
    models = {}
    steps = {}
    for name, options in IMPLEMENTATIONS.items():
        model = copy.deepcopy(base).train().requires_grad_(True)
        for module in model.inference_modules():
            module.requires_grad_(False)
        models[name] = model
        steps[name] = training_step(model, options)
        for _ in range(3):
            steps[name]()
    profiled = profile(steps["for-loop"], 5)
    rates: dict[str, list[float]] = {name: [] for name in steps}
    for index in range(args.rounds):
        order = list(steps)[index % len(steps) :] + list(steps)[: index % len(steps)]
        for name in order:
            start = time.perf_counter()
            for _ in range(args.steps):
                steps[name]()
            rates[name].append(args.steps * TRAIN_BATCH / (time.perf_counter() - start))
    medians = {name: statistics.median(r) for name, r in rates.items()}
    print(
        json.dumps(
            {
                "policy": args.policy,
                "threads": args.threads,
                "batch": TRAIN_BATCH,
                "host": host_description(torch.device("cpu")),
                "profile_for_loop_top_ops": profiled,
                "samples_per_s_median": {k: round(v, 1) for k, v in medians.items()},
                "ratio_to_for_loop": {
                    k: round(v / medians["for-loop"], 3) for k, v in medians.items()
                },
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
