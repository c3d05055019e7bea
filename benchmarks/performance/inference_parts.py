"""Where the time of one VQ-BeT `act()` goes, at batch 1 on the CPU.

    python benchmarks/performance/inference_parts.py [--policy zoo:pusht] [--threads 1] [--rounds 5]
        [--dtype float64|float32] [--inductor]

Times, in alternating rounds of 300 calls after a warm-up (p50 over all rounds, ms): the
whole `act()`; the compiled sampling graph it calls; the same graph compiled without
`optimize_for_inference`; and the GPT's bare forward pass as sampling runs it (the last
position's features), compiled like the graph; and that pass's matrix products alone, each
weight times as many tokens as the pass gives it, run one after another (eager, so with
their call overhead): the floor that the rest of the network, the heads and the policy's
bookkeeping sit on. `--inductor` also times the GPT's pass through `torch.compile` (its
compilation, tens of seconds, is not timed).
`--dtype float32` times all of it in float32 instead of float64 (the policy loaded with
`dtype="float32"`, as `--dtype float32` on the command line does); in float32 with the
extra `onnx`, the sampling graph and the GPT's pass are also timed on onnxruntime (as
`--backend onnxruntime` runs them, and the graph's bare `session.run` without the wrapper
that takes and gives tensors), and `act()` runs on the policy's default backend (auto:
onnxruntime at batch 1). Prints one JSON object.
"""

from __future__ import annotations

import argparse
import copy
import json
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vqbet_cli import load_policy
from vqbet_cli.models import onnx_graph
from vqbet_cli.models.compiled import compile_for_inference
from vqbet_cli.models.gpt import GPT, LastFeatures
from vqbet_cli.timing.measure import time_calls


def matrix_products(gpt: GPT, tokens: int, dtype: torch.dtype) -> Callable[[], None]:
    """A call running the weight products of `gpt.last_features` on `tokens` positions:
    the input projection and every block's qkv, output projection and two MLP layers (the
    last block's three after attention on one position)."""
    last = len(gpt.blocks) - 1
    layers: list[tuple[nn.Linear, int]] = [(gpt.embed, tokens)]
    for index, block in enumerate(gpt.blocks):
        rows = 1 if index == last else tokens
        layers += [(block.attn.qkv, tokens), (block.attn.proj, rows)]
        layers += [(block.mlp[0], rows), (block.mlp[2], rows)]
    inputs = [torch.randn(rows, layer.in_features, dtype=dtype) for layer, rows in layers]
    weights = [(m.weight.detach().to(dtype), m.bias.detach().to(dtype)) for m, _ in layers]

    def run() -> None:
        for x, (w, b) in zip(inputs, weights, strict=True):
            F.linear(x, w, b)

    return run


ORT = "onnxruntime"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="zoo:pusht")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--inductor", action="store_true", help="also time torch.compile")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    policy = load_policy(args.policy, dtype=args.dtype)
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
    gpt = compile_for_inference(LastFeatures(model.gpt), (tokens,))
    obs = history[0, -1].numpy().astype(np.float32)
    policy.reset(1)
    cases = {
        "act": lambda: policy.act(obs),
        "sampling_graph": lambda: graph(*example),
        "sampling_graph_without_optimize_for_inference": lambda: plain(*example),
        "gpt_forward": lambda: gpt(tokens),
        "gpt_matrix_products": matrix_products(model.gpt, policy.obs_window, dtype),
    }
    if dtype == torch.float32 and onnx_graph.available():
        onnx_sampling = compile_for_inference(model.sampling_graph(), example, backend=ORT)
        onnx_gpt = compile_for_inference(LastFeatures(model.gpt), (tokens,), backend=ORT)
        session, fed = onnx_sampling._session(True)
        feeds = {name: example[i].numpy() for i, name in fed}
        cases["sampling_graph_onnxruntime"] = lambda: onnx_sampling(*example)
        cases["sampling_graph_onnxruntime_session_run"] = lambda: session.run(None, feeds)
        cases["gpt_forward_onnxruntime"] = lambda: onnx_gpt(tokens)
    if args.inductor:
        with torch.no_grad():
            compiled = torch.compile(LastFeatures(model.gpt).eval())
            compiled(tokens)  # compiles here, untimed
        cases["gpt_forward_inductor"] = lambda: compiled(tokens)
    seconds: dict[str, list[float]] = {name: [] for name in cases}
    with torch.inference_mode():
        for index in range(args.rounds):
            for name, call in cases.items():
                seconds[name] += time_calls(call, 300, 50 if index == 0 else 10)
    result = {name: round(float(np.median(s)) * 1e3, 4) for name, s in seconds.items()}
    report = {"policy": args.policy, "threads": args.threads, "dtype": args.dtype}
    report["act_backend"] = policy.active_backend
    print(json.dumps({**report, "ms_p50": result}))


if __name__ == "__main__":
    main()
