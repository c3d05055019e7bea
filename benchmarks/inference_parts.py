"""Where the time of one VQ-BeT `act()` goes, at batch 1 on the CPU.

    python benchmarks/inference_parts.py [--policy zoo:pusht] [--threads 1] [--rounds 5]
        [--dtype float64|float32]

Times, in alternating rounds of 300 calls after a warm-up (p50 over all rounds, ms): the
whole `act()`; the compiled sampling graph it calls; the same graph compiled without
`optimize_for_inference`; and the GPT's bare forward pass, compiled like the graph.
`--dtype float32` times the graph and the GPT in float32 instead of the policy's float64
(what a float32 inference path would cost; `act()` itself always runs in float64, so it is
left out). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import copy
import json

import numpy as np
import torch

from vqbet_cli import load_policy
from vqbet_cli.bench.measure import time_calls
from vqbet_cli.models.compiled import compile_for_inference


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="zoo:pusht")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    policy = load_policy(args.policy)
    model = copy.deepcopy(policy.model).to(dtype)
    rng = np.random.default_rng(0)
    norm = model.obs_normalizer
    window = torch.from_numpy(rng.standard_normal((1, policy.obs_window, policy.obs_dim)))
    history = window.to(dtype) * norm.std + norm.mean
    uniforms = torch.rand(1, policy.n_random, dtype=dtype)
    temperature = torch.tensor(1.0, dtype=dtype)
    example = (history, uniforms, temperature)
    graph = compile_for_inference(model.sampling_graph().to(dtype), example)
    plain = compile_for_inference(model.sampling_graph().to(dtype), example, optimize=False)
    tokens = norm(history)
    gpt = compile_for_inference(model.gpt, (tokens,))
    obs = history[0, -1].numpy().astype(np.float32)
    policy.reset(1)
    cases = {
        "act": lambda: policy.act(obs),
        "sampling_graph": lambda: graph(*example),
        "sampling_graph_without_optimize_for_inference": lambda: plain(*example),
        "gpt_forward": lambda: gpt(tokens),
    }
    if dtype != torch.float64:
        del cases["act"]
    seconds: dict[str, list[float]] = {name: [] for name in cases}
    with torch.inference_mode():
        for index in range(args.rounds):
            for name, call in cases.items():
                seconds[name] += time_calls(call, 300, 50 if index == 0 else 10)
    result = {name: round(float(np.median(s)) * 1e3, 4) for name, s in seconds.items()}
    report = {"policy": args.policy, "threads": args.threads, "dtype": args.dtype}
    print(json.dumps({**report, "ms_p50": result}))


if __name__ == "__main__":
    main()
