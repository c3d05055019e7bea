"""Inference graphs run by onnxruntime: a module exported once through torch's ONNX exporter
and called like the traced graph (torch tensors in, torch tensors out).

At batch 1 a small network's time on the CPU is mostly per-operator overhead, which
onnxruntime keeps far below TorchScript's (zoo:pusht's sampling graph: docs/results.md).
The backend is the optional extra `onnx` (onnxruntime and onnxscript); float32 on the CPU
only. A graph exported at one batch size runs at that size: batch 1 (one robot) has its own
graph with every shape fixed; other sizes share one graph whose batch dimension is free.
"""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from vqbet_cli.errors import UsageError

OPSET = 23


MISSING = "the onnxruntime backend needs the optional extra: pip install 'vqbet-cli[onnx]'"


def available() -> bool:
    """Whether onnxruntime and the exporter's onnxscript are installed."""
    try:
        import onnxruntime  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError:
        return False
    return True


class OnnxGraph:
    """`module` run by onnxruntime at `threads` intra-op threads. Calls take the example's
    inputs (tensors whose first dimension is the batch, or 0-d) at any batch size and
    return what the module returns, as CPU tensors."""

    def __init__(self, module: torch.nn.Module, example: tuple[torch.Tensor, ...], threads: int):
        if not available():
            raise UsageError(MISSING)
        self.module = module.eval()
        self.example = example
        self.threads = threads
        self._sessions: dict[bool, Any] = {}  # one-row graph (True) and any-rows graph (False)
        self._names = [f"input{i}" for i in range(len(example))]
        # Build the graph of the example's batch size now, so that export errors surface at
        # construction (where a caller can fall back) rather than at the first step.
        self._session(int(example[0].shape[0]) == 1)

    def __call__(self, *inputs: torch.Tensor) -> Any:
        session, fed = self._session(int(inputs[0].shape[0]) == 1)
        outputs = session.run(None, {name: inputs[i].numpy() for i, name in fed})
        tensors = tuple(torch.from_numpy(o) for o in outputs)
        return tensors if len(tensors) > 1 else tensors[0]

    def bound(self, inputs: Sequence[np.ndarray]) -> Callable[[], list[np.ndarray]]:
        """A call of the graph on `inputs` (C-contiguous arrays of the example's dtypes,
        which the caller updates in place between calls: the graph reads them where they
        lie) that writes into output arrays and returns them (each call overwrites them).
        The fastest way to call it at batch 1: no per-call conversion or allocation."""
        import onnxruntime

        session, fed = self._session(int(inputs[0].shape[0]) == 1)
        first = session.run(None, {name: inputs[i] for i, name in fed})
        outputs = [np.empty_like(array) for array in first]
        binding = session.io_binding()
        # The OrtValues share the arrays' memory without holding the arrays: the closure
        # keeps both alive (a freed input would be read as garbage).
        arrays = list(inputs)
        values = [onnxruntime.OrtValue.ortvalue_from_numpy(inputs[i]) for i, _ in fed]
        values += [onnxruntime.OrtValue.ortvalue_from_numpy(array) for array in outputs]
        for (_, name), value in zip(fed, values, strict=False):
            binding.bind_ortvalue_input(name, value)
        for meta, value in zip(session.get_outputs(), values[len(fed) :], strict=True):
            binding.bind_ortvalue_output(meta.name, value)
        # The compiled session's own call skips the Python wrapper's per-call checks (for
        # graph capture on WebGPU), which cost a noticeable share of a batch-1 step.
        native = getattr(session, "_sess", None), getattr(binding, "_iobinding", None)
        if native[0] is not None and native[1] is not None:
            run, bound = native[0].run_with_iobinding, native[1]
        else:
            run, bound = session.run_with_iobinding, binding

        def call() -> list[np.ndarray]:
            run(bound, None)
            return outputs

        call.arrays = arrays  # type: ignore[attr-defined]
        call.values = values  # type: ignore[attr-defined]

        return call

    def _session(self, one_row: bool) -> tuple[Any, list[tuple[int, str]]]:
        if one_row not in self._sessions:
            example = self.example if one_row else _rows(self.example, 2)
            model = _export(self.module, example, self._names, dynamic=not one_row)
            session = _session(model, self.threads)
            # The exporter drops inputs the graph does not read (BC draws no uniforms).
            wanted = {i.name for i in session.get_inputs()}
            fed = [(i, name) for i, name in enumerate(self._names) if name in wanted]
            self._sessions[one_row] = (session, fed)
        return self._sessions[one_row]


def _rows(example: tuple[torch.Tensor, ...], rows: int) -> tuple[torch.Tensor, ...]:
    """The example with every batched input repeated (or cut) to `rows` rows."""
    return tuple(t if t.dim() == 0 else t[:1].expand(rows, *t.shape[1:]).clone() for t in example)


def _export(
    module: torch.nn.Module, example: tuple[torch.Tensor, ...], names: list[str], dynamic: bool
) -> bytes:
    """The ONNX model of `module` on `example` (bytes); `dynamic`: the batch dimension free."""
    shapes = None
    if dynamic:
        rows = torch.export.Dim("rows", min=2)
        shapes = tuple(None if t.dim() == 0 else {0: rows} for t in example)
    # The exporter reports its progress on stdout and its registry on the log: neither is
    # for the user of a policy (and stdout may be a JSON report).
    logs = [logging.getLogger(name) for name in ("torch.onnx", "onnxscript")]
    levels = [log.level for log in logs]
    for log in logs:
        log.setLevel(logging.ERROR)
    try:
        with (
            warnings.catch_warnings(),
            contextlib.redirect_stdout(io.StringIO()),
            torch.no_grad(),
        ):
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                module,
                example,
                dynamo=True,
                # Opset 23 has Attention: one node for scaled_dot_product_attention instead of
                # its decomposition into about ten a layer.
                opset_version=OPSET,
                input_names=names,
                dynamic_shapes=shapes,
                custom_translation_table=_translations(),
                verbose=False,
                # onnxruntime optimises the graph when it loads it; the exporter's own pass
                # takes minutes on an unrolled denoising loop.
                optimize=False,
            )
    finally:
        for log, level in zip(logs, levels, strict=True):
            log.setLevel(level)
    return program.model_proto.SerializeToString()


def _session(model: bytes, threads: int) -> Any:
    """An onnxruntime session of `model`; its refusals (plain Exceptions) as RuntimeError,
    like the exporter's."""
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = max(1, threads)
    options.inter_op_num_threads = 1
    options.log_severity_level = 3  # errors only
    try:
        return onnxruntime.InferenceSession(model, options, providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime's errors share no narrower base
        raise RuntimeError(f"onnxruntime refused the graph: {error}") from error


def _translations() -> dict[Any, Any]:
    """ONNX forms of the operators the exporter has none for."""
    return {torch.ops.prims.ndtri.default: _ndtri, torch.ops.aten.special_ndtri.default: _ndtri}


# Acklam's rational approximation of the standard normal quantile (relative error below
# 1.2e-9 in float64): a central piece and two tails.
_CENTRAL_NUM = (-39.69683028665376, 220.9460984245205, -275.9285104469687, 138.3577518672690,
                -30.66479806614716, 2.506628277459239)  # fmt: skip
_CENTRAL_DEN = (-54.47609879822406, 161.5858368580409, -155.6989798598866, 66.80131188771972,
                -13.28068155288572, 1.0)  # fmt: skip
_TAIL_NUM = (-0.007784894002430293, -0.3223964580411365, -2.400758277161838, -2.549732539343734,
             4.374664141464968, 2.938163982698783)  # fmt: skip
_TAIL_DEN = (0.007784695709041462, 0.3224671290700398, 2.445134137142996, 3.754408661907416, 1.0)
_TAIL_BELOW = 0.02425


def _ndtri(p: Any) -> Any:
    """The normal quantile of p in (0, 1), elementwise, in ONNX operators. Computed in
    float64: in float32 the central piece's alternating coefficients cancel to 1e-4."""
    from onnx import TensorProto, helper
    from onnxscript import opset18 as op

    x = op.Cast(p, to=TensorProto.DOUBLE)

    def const(value: float) -> Any:
        return op.Constant(value=helper.make_tensor("c", TensorProto.DOUBLE, [], [value]))

    def poly(coefficients: tuple[float, ...], t: Any) -> Any:
        total = const(coefficients[0])
        for c in coefficients[1:]:
            total = op.Add(op.Mul(total, t), const(c))
        return total

    q = op.Sub(x, const(0.5))
    r = op.Mul(q, q)
    central = op.Div(op.Mul(poly(_CENTRAL_NUM, r), q), poly(_CENTRAL_DEN, r))
    # The tails use the smaller of p and 1 - p, and the sign of q.
    small = op.Min(x, op.Sub(const(1.0), x))
    s = op.Sqrt(op.Mul(const(-2.0), op.Log(small)))
    tail = op.Div(poly(_TAIL_NUM, s), poly(_TAIL_DEN, s))
    tail = op.Where(op.Less(q, const(0.0)), tail, op.Neg(tail))
    return op.CastLike(op.Where(op.Less(small, const(_TAIL_BELOW)), tail, central), p)
