"""Where onnxruntime spends a policy's batch-1 sampling graph: its profiler's per-node
kernel times, summed by operator type, against the wall time of the same calls.

    python benchmarks/performance/ort_profile.py [--policy zoo:blockpush] [--threads 1]
        [--calls 2000]

The graph is the one `act()` runs at batch 1 in float32 (exported the same way, on a
session with profiling on). The gap between the wall time per call and the nodes' summed
kernel time is onnxruntime's own per-node and per-call cost. Prints one JSON object:
per-call wall and kernel time (us), the node count, and per operator type its nodes, us per
call and share of the kernel time.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import defaultdict

import numpy as np
import torch

from vqbet_cli import load_policy
from vqbet_cli.models import onnx_graph


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="zoo:blockpush")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--calls", type=int, default=2000)
    options = parser.parse_args()
    torch.set_num_threads(options.threads)
    import onnxruntime

    policy = load_policy(options.policy, dtype="float32", backend="onnxruntime")
    obs_dim = policy.model.obs_normalizer.mean.shape[-1]
    policy.reset()
    policy.act(np.zeros(obs_dim, dtype=np.float32))  # builds the batch-1 graph
    graph = policy._graph()
    model = onnx_graph._export(graph.module, graph.example, graph._names, dynamic=False)
    with tempfile.TemporaryDirectory() as folder:
        settings = onnxruntime.SessionOptions()
        settings.intra_op_num_threads = options.threads
        settings.inter_op_num_threads = 1
        settings.enable_profiling = True
        settings.profile_file_prefix = os.path.join(folder, "profile")
        session = onnxruntime.InferenceSession(model, settings, providers=["CPUExecutionProvider"])
        wanted = {i.name for i in session.get_inputs()}
        feed = {n: graph.example[i].numpy() for i, n in enumerate(graph._names) if n in wanted}
        for _ in range(200):
            session.run(None, feed)
        start = time.perf_counter()
        for _ in range(options.calls):
            session.run(None, feed)
        wall_us = 1e6 * (time.perf_counter() - start) / options.calls
        with open(session.end_profiling()) as handle:
            events = json.load(handle)
    kernels = [e for e in events if e.get("cat") == "Node" and e["name"].endswith("_kernel_time")]
    calls = 200 + options.calls + 1  # the warm-up, the timed calls, and the session's first
    by_type: dict[str, list[float]] = defaultdict(list)
    for event in kernels:
        by_type[event["args"]["op_name"]].append(float(event["dur"]))
    nodes = {e["name"] for e in kernels}
    total = sum(sum(v) for v in by_type.values()) / calls
    rows = {
        op: {
            "nodes": len({e["name"] for e in kernels if e["args"]["op_name"] == op}),
            "us_per_call": sum(durations) / calls,
            "share": sum(durations) / calls / total if total else 0.0,
        }
        for op, durations in sorted(by_type.items(), key=lambda kv: -sum(kv[1]))
    }
    print(json.dumps({
        "policy": options.policy,
        "threads": options.threads,
        "calls": options.calls,
        # The profiler's own cost is in this wall time too: compare it with the kernels'.
        "wall_us_per_call_profiled": wall_us,
        "kernel_us_per_call": total,
        "nodes": len(nodes),
        "by_op_type": rows,
    }, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
