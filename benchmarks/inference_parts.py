"""Where the time of one VQ-BeT `act()` goes, at batch 1 on the CPU.

    python benchmarks/inference_parts.py [--policy zoo:pusht] [--threads 1] [--rounds 5]

Times, in alternating rounds of 300 calls after a warm-up (p50 over all rounds, ms): the
whole `act()`; the compiled sampling graph it calls; the same graph compiled without
`optimize_for_inference`; and the GPT's bare forward pass, compiled like the graph.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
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
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    policy = load_policy(args.policy)
    model = policy.model
    rng = np.random.default_rng(0)
    norm = model.obs_normalizer
    window = torch.from_numpy(rng.standard_normal((1, policy.obs_window, policy.obs_dim)))
    history = window * norm.std + norm.mean
    uniforms = torch.rand(1, policy.n_random, dtype=torch.float64)
    temperature = torch.tensor(1.0, dtype=torch.float64)
    example = (history, uniforms, temperature)
    graph = compile_for_inference(model.sampling_graph(), example)
    plain = compile_for_inference(model.sampling_graph(), example, optimize=False)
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
    seconds: dict[str, list[float]] = {name: [] for name in cases}
    with torch.inference_mode():
        for index in range(args.rounds):
            for name, call in cases.items():
                seconds[name] += time_calls(call, 300, 50 if index == 0 else 10)
    result = {name: round(float(np.median(s)) * 1e3, 4) for name, s in seconds.items()}
    print(json.dumps({"policy": args.policy, "threads": args.threads, "ms_p50": result}))


if __name__ == "__main__":
    main()
