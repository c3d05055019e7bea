"""One way to turn an inference module into a fast graph, for the policy and its benchmark."""

from __future__ import annotations

import warnings
from typing import Any

import torch


def compile_for_inference(
    module: torch.nn.Module, example: tuple[Any, ...], optimize: bool = True, backend: str = "torch"
) -> Any:
    """`module` as a graph called like the module (tensors in, tensors out).

    backend "torch": traced on `example`, frozen, and (`optimize`, on the CPU) passed through
    TorchScript's inference optimisations (weights pre-transposed for plain matmuls: 10-18%
    off zoo:pusht's sampling graph at batch 1, `benchmarks/performance/inference_parts.py`).
    "onnxruntime": exported to ONNX and run by onnxruntime at torch's thread count
    (models.onnx_graph). Raises what tracing or exporting raises (RuntimeError and kin)."""
    if backend == "onnxruntime":
        from vqbet_cli.models.onnx_graph import OnnxGraph

        return OnnxGraph(module, example, torch.get_num_threads())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer chatter about constants
        traced = torch.jit.trace(module.eval(), example, check_trace=False)
        frozen = torch.jit.freeze(traced)
        on_cpu = all(t.device.type == "cpu" for t in example if isinstance(t, torch.Tensor))
        return torch.jit.optimize_for_inference(frozen) if optimize and on_cpu else frozen
