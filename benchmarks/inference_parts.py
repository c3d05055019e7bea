"""Where the time of one VQ-BeT `act()` goes, at batch 1 on the CPU.

    python benchmarks/inference_parts.py [--policy zoo:pusht] [--threads 1] [--rounds 5]

Times, in alternating rounds of 300 calls after a warm-up (p50 over all rounds, ms): the
whole `act()`; the compiled sampling graph it calls; the same graph drawing codes layer by
layer instead of all layers at once; the GPT's full forward pass and its last-position pass
(both compiled the same way); and the graph compiled without `optimize_for_inference`.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import warnings

import numpy as np
import torch

from vqbet_cli import load_policy
from vqbet_cli.bench.measure import time_calls
from vqbet_cli.models.compiled import compile_for_inference


class _Full(torch.nn.Module):
    def __init__(self, gpt: torch.nn.Module) -> None:
        super().__init__()
        self.gpt = gpt

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.gpt(tokens)[:, -1]


class _Last(_Full):
    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.gpt.last_features(tokens)


def _plain_frozen(module: torch.nn.Module, example: tuple) -> torch.jit.ScriptModule:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.jit.freeze(torch.jit.trace(module.eval(), example, check_trace=False))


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
    by_layer_module = model.sampling_graph()
    by_layer_module.all_layers_at_once = False
    by_layer = compile_for_inference(by_layer_module, example)
    plain = _plain_frozen(model.sampling_graph(), example)
    tokens = norm(history)
    full = compile_for_inference(_Full(model.gpt), (tokens,))
    last = compile_for_inference(_Last(model.gpt), (tokens,))
    obs = history[0, -1].numpy().astype(np.float32)
    policy.reset(1)
    cases = {
        "act": lambda: policy.act(obs),
        "sampling_graph": lambda: graph(*example),
        "sampling_graph_layer_by_layer": lambda: by_layer(*example),
        "sampling_graph_without_optimize_for_inference": lambda: plain(*example),
        "gpt_full_pass": lambda: full(tokens),
        "gpt_last_position_pass": lambda: last(tokens),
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
