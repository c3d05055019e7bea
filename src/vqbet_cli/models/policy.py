"""The policy users run: raw observations in, actions in environment units out.

`load_policy` takes a run directory, a policy artefact folder, or a zoo name (`zoo:pusht`).
The returned `Policy` keeps the observation history, executes action chunks (closed loop
with averaging of overlapping predictions, or open loop) and samples its codes with its own
seeded generator, so the same seed gives the same actions. `eval`, `rollout` and `deploy`
all use this object.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from vqbet_cli import observations
from vqbet_cli.errors import UsageError
from vqbet_cli.models.compiled import compile_for_inference

CHUNK_MODES = ("average", "receding")


@dataclass
class SamplingConfig:
    temperature: float = 1.0  # 0 = argmax
    # "average" (closed loop, overlapping chunks averaged) or "receding" (open loop);
    # None: the model's default (`default_execution`: average, diffusion receding).
    chunk_mode: str | None = None
    action_horizon: int | None = None  # receding: actions per prediction (None: the model's)
    seed: int = 0
    # Give code combinations the training data never used probability 0 (VQ-BeT only).
    mask_dead_codes: bool = False

    def validate(self, chunk: int) -> None:
        if self.chunk_mode not in CHUNK_MODES:
            raise UsageError(f"chunk mode must be one of {', '.join(CHUNK_MODES)}")
        if not (math.isfinite(self.temperature) and self.temperature >= 0):
            raise UsageError("temperature must be a finite number >= 0")
        if self.seed < 0:
            raise UsageError("the sampling seed must be >= 0")
        if self.action_horizon is not None and not 1 <= self.action_horizon <= chunk:
            raise UsageError(f"action horizon must be between 1 and the chunk length {chunk}")


# Inference runs in float32 by default. float64 makes a row's result independent, to
# float32 precision, of how many other rows share its batch (float32 matmuls round
# differently per batch shape), so batched and one-at-a-time evaluation give the same
# actions: the choice for checks of that (`--dtype float64`), not for robots.
INFERENCE_DTYPES = {"float64": torch.float64, "float32": torch.float32}
DEFAULT_INFERENCE_DTYPE = "float32"
# Where the sampling graph runs: TorchScript ("torch"), onnxruntime, or "auto": onnxruntime
# for one row (act(), a robot, `--batch 1`) in float32 on the CPU where it is installed,
# TorchScript for batches (whose matrix products hide the per-operator cost onnxruntime
# saves, and whose any-size graph takes onnxruntime's exporter long to build).
INFERENCE_BACKENDS = ("auto", "torch", "onnxruntime")
DEFAULT_INFERENCE_BACKEND = "auto"


def check_inference_names(dtype: str, backend: str) -> None:
    """A UsageError for an unknown inference dtype or backend name."""
    inference_dtype(dtype)
    _check_backend_name(backend)


def _check_backend_name(name: str) -> None:
    if name not in INFERENCE_BACKENDS:
        raise UsageError(
            f"unknown inference backend {name!r}; choose one of {', '.join(INFERENCE_BACKENDS)}"
        )


def check_backend(name: str, dtype: torch.dtype, device: torch.device) -> None:
    """A UsageError for an unknown backend or one that cannot serve this dtype and device."""
    _check_backend_name(name)
    if name != "onnxruntime":
        return
    from vqbet_cli.models import onnx_graph

    if dtype != torch.float32 or device.type != "cpu":
        raise UsageError("the onnxruntime backend runs float32 on the CPU; use --backend torch")
    if not onnx_graph.available():
        raise UsageError(onnx_graph.MISSING)


def inference_dtype(name: str) -> torch.dtype:
    """The torch dtype of an inference dtype's name; a UsageError for any other name."""
    if name not in INFERENCE_DTYPES:
        raise UsageError(
            f"unknown inference dtype {name!r}; choose one of {', '.join(INFERENCE_DTYPES)}"
        )
    return INFERENCE_DTYPES[name]


UNIFORM_BLOCK = 256  # predictions' worth of uniforms drawn at once per row


class Policy:
    """A trained policy (VQ-BeT or a baseline) for one or many environments at once.

    The model provides `obs_dim`, `action_dim`, `chunk`, `obs_window`, `random_numbers`,
    `inference_modules()` and `predict(obs, temperature, uniforms=...)` (see VQBeT), and
    may provide `sampling_graph()`, the module `(obs, uniforms, temperature) -> (chunks,
    codes)` that the policy traces and freezes.

    Each environment row samples its codes from its own generator, seeded by the sampling
    seed and the row's key (its episode seed in evaluations), so an episode's actions do
    not depend on the other episodes run beside it.
    """

    def __init__(
        self,
        model: Any,
        info: dict[str, Any],
        sampling: SamplingConfig | None = None,
        device: str = "cpu",
        fast: bool = True,
        dtype: str = DEFAULT_INFERENCE_DTYPE,
        backend: str = DEFAULT_INFERENCE_BACKEND,
    ) -> None:
        from vqbet_cli.device import resolve_device
        from vqbet_cli.models.observed import EncodedModel

        self.dtype = inference_dtype(dtype)
        self.device = resolve_device(device)
        check_backend(backend, self.dtype, self.device)
        self.backend = backend
        self._on_cpu = self.device.type == "cpu"
        # A policy over named parts (cameras, state) encodes each step's parts once into
        # features and keeps the window of features; its method's model reads those.
        self.encoder: Any = None
        if isinstance(model, EncodedModel):
            self.encoder = copy.deepcopy(model.encoder).eval().to(self.device, self.dtype)
            self.encoder.requires_grad_(False)
            if fast:  # the networks as graphs, like the sampling path (see `_graph`)
                self.encoder.images.trace_networks()
            model = model.model
        # A copy: the caller's model (perhaps one still training) keeps its dtype and device.
        self.model = copy.deepcopy(model).eval().to(self.device, self.dtype)
        # Nothing here is trained: without gradients the traced graph needs no inference-mode
        # context per step (the eager path still enters one).
        self.model.requires_grad_(False)
        for module in self.model.inference_modules():
            module.to(self.device, self.dtype).requires_grad_(False)
        self.info = info
        # Unset chunk mode and horizon: the model's own (its receding horizon only where
        # receding is its own mode; otherwise a receding policy executes whole chunks).
        mode, horizon = model.default_execution
        self.sampling = dataclasses.replace(sampling or SamplingConfig())
        if self.sampling.chunk_mode is None:
            self.sampling.chunk_mode = mode
        if self.sampling.chunk_mode == "receding" and self.sampling.action_horizon is None:
            self.sampling.action_horizon = horizon if mode == "receding" else model.chunk
        if self.sampling.mask_dead_codes:
            if not hasattr(self.model, "mask_dead_codes"):
                raise UsageError(
                    f"dead-code masking applies to VQ-BeT's codes; this policy is "
                    f"{info.get('method', type(model).__name__)}"
                )
            self.model.mask_dead_codes()
        self.chunk = model.chunk
        self.n_random = model.random_numbers
        self.sampling.validate(self.chunk)
        self.obs_window = model.obs_window
        # A goal-conditioned model reads g goal observations before the window; they sit
        # at the front of the history buffer (`set_goals`) and never shift.
        self.goal_window = int(getattr(model, "goal_window", 0))
        self.obs_dim, self.action_dim = model.obs_dim, model.action_dim
        self.last_codes: np.ndarray | None = None
        # `fast`: run the traced sampling graph (see `_graph`); False: the eager modules.
        self.fast = fast
        # Built graphs by backend ("torch", "onnxruntime"); False where building failed.
        self._graphs: dict[str, Any] = {}
        # An onnxruntime graph bound to this policy's buffers (`_run_bound`), and the
        # history buffer it was bound to.
        self._bound: tuple[np.ndarray, Any] | None = None
        # act()'s step on that binding (`_one_row_step`), or None: the general path serves.
        self._one_row: Any = None
        self._rows_backend = "torch"  # the backend serving this batch's rows (`reset`)
        self._temperature = torch.tensor(
            self.sampling.temperature, dtype=self.dtype, device=self.device
        )
        self.reset()

    @property
    def dtype_name(self) -> str:
        """The inference dtype's name: "float64" or "float32"."""
        return str(self.dtype).removeprefix("torch.")

    @property
    def active_backend(self) -> str:
        """The backend that serves the current batch's predictions: "torch" or
        "onnxruntime" (a graph onnxruntime could not build is served by torch)."""
        if self._rows_backend == "onnxruntime" and self._graphs.get("onnxruntime") is False:
            return "torch"
        return self._rows_backend

    @property
    def compiled_graph(self) -> Any:
        """The graph built for the current batch's backend, or None (not built yet, or the
        eager modules serve)."""
        return self._graphs.get(self.active_backend) or None

    @property
    def env(self) -> str | None:
        return self.info.get("env")

    @property
    def goal_source(self) -> str:
        """How the policy's training goals were taken (GoalConfig.source): commanded goals
        are built the same way."""
        return str((self.info.get("goal") or {}).get("source", "final"))

    def reset(self, batch_size: int = 1, keys: Sequence[int] | None = None) -> None:
        """Forget the history; the next observation starts an episode for each of B envs.

        `keys`: one integer per row naming its sampling stream (default 0 .. B-1)."""
        keys = list(range(batch_size)) if keys is None else [int(k) for k in keys]
        if len(keys) != batch_size:
            raise UsageError(f"reset got {len(keys)} keys for {batch_size} rows")
        self.batch_size = batch_size
        self._rows_backend = self._backend_for(batch_size)
        self._rngs = [np.random.default_rng([self.sampling.seed, key]) for key in keys]
        # Uniforms are drawn from each row's generator UNIFORM_BLOCK predictions at a time:
        # the same stream as one draw per prediction, at a fraction of the per-step cost.
        self._use_uniforms(np.zeros((0, batch_size, self.n_random)))
        # The per-step bookkeeping lives in numpy: at batch 1 a torch op costs several
        # microseconds of dispatch, a numpy one about one. Buffers are preallocated:
        # history (B, h, O); for closed loop, the running sums (B, n, A) of the predictions
        # made so far for each of the next n steps; for open loop, the chunk being executed.
        # With goals, the history's first g rows hold each row's goal: (B, g + h, O).
        self._history = np.zeros(
            (batch_size, self.goal_window + self.obs_window, self.obs_dim),
            dtype=_numpy_dtype(self.dtype),
        )
        self._has_goals = False
        self._history_tensor = self._to_device(torch.from_numpy(self._history))
        self._no_uniforms = self._empty_uniforms(batch_size)
        self._sums = np.zeros((batch_size, self.chunk, self.action_dim), dtype=np.float64)
        self._filled = 0  # predictions summed into the current step (the same for every row)
        self._queue = np.zeros((batch_size, self.chunk, self.action_dim), dtype=np.float64)
        self._queue_left = 0
        self._step = 0
        self._one_row = None

    def set_goals(self, goals: np.ndarray) -> None:
        """Command each row's goal (goal-conditioned policies): (B, g, O) goal observations
        in environment units, or (B, O), one observation repeated over the goal window.
        Call after `reset`; the goal holds until the next reset."""
        if not self.goal_window:
            raise UsageError("this policy is not goal-conditioned: it takes no goals")
        goals = np.asarray(goals, dtype=np.float32)
        g, rows = self.goal_window, self.batch_size
        if goals.ndim == 2:
            goals = np.repeat(goals[:, None], g, axis=1)
        if goals.shape != (rows, g, self.obs_dim):
            raise UsageError(
                f"expected goals of shape ({rows}, {g}, {self.obs_dim}) or ({rows},"
                f" {self.obs_dim}), got {tuple(np.shape(goals))}"
            )
        if not np.isfinite(goals).all():
            raise UsageError("goals hold NaN or inf")
        self._history[:, :g] = goals
        self._has_goals = True

    def keep_rows(self, rows: Sequence[int] | np.ndarray) -> None:
        """Continue with only these rows (in this order): finished episodes drop out."""
        index = np.asarray(rows, dtype=np.int64)
        self._history = self._history[index]
        self._history_tensor = self._to_device(torch.from_numpy(self._history))
        self._no_uniforms = self._empty_uniforms(len(index))
        self._sums = self._sums[index]
        self._queue = self._queue[index]
        self._rngs = [self._rngs[int(i)] for i in index]
        self._use_uniforms(self._uniforms[:, index], self._uniform_row)
        if self.last_codes is not None:
            self.last_codes = self.last_codes[index]
        self.batch_size = len(self._rngs)
        self._one_row = None

    def _predict(self) -> np.ndarray:
        """Chunks (B, n, A) in environment units for the current history."""
        if self.goal_window and not self._has_goals:
            raise UsageError(
                f"this policy is goal-conditioned (a goal of {self.goal_window} observations):"
                " command a goal first (set_goals)"
            )
        uniforms = self._next_uniforms() if self.n_random else None
        # On the CPU the tensor shares the history buffer's memory; elsewhere it is a copy.
        history = self._history_tensor
        if not self._on_cpu:
            history = history.copy_(torch.from_numpy(self._history))
        # The graph samples; temperature 0 (argmax) takes the eager path. A model that draws
        # no random numbers (BC) has nothing to sample, so the graph serves it always.
        use_graph = self.sampling.temperature > 0 or not self.n_random
        graph = self._graph() if use_graph else None
        if graph is not None and hasattr(graph, "bound") and self._on_cpu:
            chunks, codes = self._run_bound(graph)
            self.last_codes = codes.copy()  # the buffer is the next prediction's too
            return chunks
        if graph is not None:
            chunks, codes = graph(
                history, self._no_uniforms if uniforms is None else uniforms, self._temperature
            )
        else:
            with torch.inference_mode():
                chunks, codes = self.model.predict(
                    history, self.sampling.temperature, uniforms=uniforms
                )
        self.last_codes = self._to_numpy(codes)
        return self._to_numpy(chunks)

    def _run_bound(self, graph: Any) -> list[np.ndarray]:
        """Chunks and codes from an onnxruntime graph bound to the history buffer and a
        uniforms buffer (rebound when `reset` or `keep_rows` replace the history)."""
        if self._bound is None or self._bound[0] is not self._history:
            self._uniform_buffer = np.zeros((self.batch_size, self.n_random), np.float32)
            temperature = np.asarray(self.sampling.temperature, dtype=np.float32)
            call = graph.bound([self._history, self._uniform_buffer, temperature])
            self._bound = (self._history, call)
            closed_loop = self.sampling.chunk_mode == "average"
            if self.batch_size == 1 and self.encoder is None and closed_loop:
                self._one_row = self._one_row_step(call)
        if self.n_random:
            self._uniform_buffer[:] = self._uniforms[self._uniform_row - 1]
        return self._bound[1]()

    def _one_row_step(self, call: Any) -> Any:
        """act() on one observation vector as one function over the bound graph: what
        `act_batch` does for one row (history, uniforms, prediction, averaging), with its
        checks and dispatch done once here rather than every step (at batch 1 on a small
        model they are a noticeable share of the step)."""
        window = self._history[0, self.goal_window :]
        uniforms = self._uniform_buffer[0]
        sums = self._sums[0]
        chunk = self.chunk

        def step(obs: np.ndarray) -> np.ndarray:
            _refuse_non_finite(obs)
            if self._step == 0:
                window[:] = obs
            else:
                window[:-1] = window[1:]
                window[-1] = obs
            if self.n_random:
                if self._uniform_row == len(self._uniforms):
                    self._draw_uniforms()
                uniforms[:] = self._uniforms[self._uniform_row, 0]
                self._uniform_row += 1
            chunks, codes = call()
            self.last_codes = codes.copy()
            self._step += 1
            if chunk == 1:
                return chunks[0, 0].astype(np.float32)
            np.add(sums, chunks[0], out=sums)
            self._filled = min(self._filled + 1, chunk)
            action = (sums[0] / self._filled).astype(np.float32)
            sums[:-1] = sums[1:]
            sums[-1] = 0.0
            return action

        return step

    def _next_uniforms(self) -> torch.Tensor:
        """(B, n_random) uniforms for one prediction, drawn even at temperature 0 so each
        row's stream advances the same way always."""
        if self._uniform_row == len(self._uniforms):
            self._draw_uniforms()
        self._uniform_row += 1
        return self._uniform_rows[self._uniform_row - 1]

    def _draw_uniforms(self) -> None:
        """The next block of every row's uniforms, served from its first prediction on."""
        block = [rng.random((UNIFORM_BLOCK, self.n_random)) for rng in self._rngs]
        self._use_uniforms(np.stack(block, axis=1))

    def _use_uniforms(self, block: np.ndarray, next_row: int = 0) -> None:
        """Serve uniforms from `block` (predictions, B, n_random) on, from row `next_row`;
        each prediction's (B, n_random) tensor is made once here, not per step."""
        self._uniforms = block
        rows = torch.from_numpy(block).to(self.dtype)
        self._uniform_rows = [self._to_device(row) for row in rows]
        self._uniform_row = next_row

    def _empty_uniforms(self, rows: int) -> torch.Tensor:
        """(rows, 0): the graph's uniforms for a model that draws none (made once per batch)."""
        return torch.zeros(rows, 0, dtype=self.dtype, device=self.device)

    def _to_numpy(self, tensor: torch.Tensor) -> np.ndarray:
        return tensor.numpy() if self._on_cpu else tensor.cpu().numpy()

    def _to_device(self, tensor: torch.Tensor) -> torch.Tensor:
        # On the CPU even a no-op `.to()` costs microseconds per step.
        return tensor if self._on_cpu else tensor.to(self.device)

    def _backend_for(self, rows: int) -> str:
        """The backend a batch of `rows` rows runs on (fixed at `reset`: rows that drop out
        later do not move the others to another backend)."""
        if self.backend != "auto":
            return self.backend
        from vqbet_cli.models import onnx_graph

        one_row_cpu32 = rows == 1 and self._on_cpu and self.dtype == torch.float32
        return "onnxruntime" if one_row_cpu32 and onnx_graph.available() else "torch"

    def _graph(self) -> Any:
        """The model's sampling path traced and frozen into one graph (TorchScript or
        onnxruntime), built at the first prediction: it computes what the eager modules
        compute (the same actions; tested), with a fraction of their per-call Python cost.
        None where the model has no such path or building fails, and the eager modules
        serve; an onnxruntime graph that cannot be built falls back to TorchScript, unless
        onnxruntime was asked for by name."""
        backend = self._rows_backend
        if backend not in self._graphs:
            self._graphs[backend] = False
            if self.fast and hasattr(self.model, "sampling_graph"):
                example = (
                    torch.from_numpy(self._history).to(self.device),
                    torch.zeros(self.batch_size, self.n_random, dtype=self.dtype).to(self.device),
                    self._temperature,
                )
                try:
                    self._graphs[backend] = compile_for_inference(
                        self.model.sampling_graph(), example, backend=backend
                    )
                except (RuntimeError, TypeError, ValueError) as error:
                    if self.backend == "onnxruntime":
                        raise UsageError(
                            f"onnxruntime cannot run this policy's sampling graph"
                            f" ({type(error).__name__}); use --backend torch"
                        ) from error
        graph = self._graphs[backend]
        if graph is False and backend == "onnxruntime":
            self._rows_backend = "torch"
            return self._graph()
        return graph or None

    def _refuse_named_parts(self, obs: Any) -> None:
        """An environment whose observation has named parts (cameras, state) cannot feed a
        policy trained on one vector of numbers: say so in one line."""
        if isinstance(obs, Mapping):
            trained = f" (trained on {self.env})" if self.env else ""
            raise UsageError(
                f"the policy takes observations of {self.obs_dim} numbers{trained};"
                f" got named parts ({', '.join(sorted(map(str, obs)))})"
            )

    def act_batch(self, obs: np.ndarray | Mapping[str, np.ndarray]) -> np.ndarray:
        """Actions (B, A) for one observation of each environment: (B, O) numbers, or for a
        policy over named parts {part: (B, ...)} (each camera's (B, H, W, 3) uint8 images,
        each state part's (B, D) numbers)."""
        if self.encoder is not None:
            self._push_history(self._features(obs))
        else:
            self._push_history(self._checked_vector(obs))
        if self.sampling.chunk_mode == "receding":
            return self._act_receding()
        chunks = self._predict()
        self._step += 1
        if self.chunk == 1:
            return chunks[:, 0].astype(np.float32)
        # Closed loop: this step's action is the mean of every prediction made for it.
        sums = self._sums
        sums += chunks
        self._filled = min(self._filled + 1, self.chunk)
        action = (sums[:, 0] / self._filled).astype(np.float32)
        sums[:, :-1] = sums[:, 1:]
        sums[:, -1] = 0.0
        return action

    def _features(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The newest step's features (B, F): one encoder pass per camera, for this step
        only (the window's earlier steps keep theirs in the history)."""
        frames, state = self.encoder.split(obs, self.batch_size)
        with torch.inference_mode():
            features = self.encoder(
                {camera: _tensor(images) for camera, images in frames.items()},
                self._to_device(torch.from_numpy(state)),
            )
        return self._to_numpy(features)

    def _checked_vector(self, obs: np.ndarray) -> np.ndarray:
        """One observation vector per row (B, O) as float32, or one clear refusal."""
        self._refuse_named_parts(obs)
        # Through float32 first: the observations the policy was trained on were float32.
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim == 2 and obs.shape[1] != self.obs_dim:
            # Another environment's observations, not a batch-size slip: say which.
            trained = f" (trained on {self.env})" if self.env else ""
            raise UsageError(
                f"the policy takes observations of {self.obs_dim} numbers{trained};"
                f" got {obs.shape[1]}"
            )
        if obs.shape != (self.batch_size, self.obs_dim):
            raise UsageError(
                f"expected observations of shape ({self.batch_size}, {self.obs_dim}),"
                f" got {tuple(obs.shape)}; call reset(batch_size) first"
            )
        _refuse_non_finite(obs)
        return obs

    def _act_receding(self) -> np.ndarray:
        horizon = self.sampling.action_horizon
        if self._queue_left == 0:
            self._queue[:] = self._predict()
            self._queue_left = horizon
        action = self._queue[:, horizon - self._queue_left]
        self._queue_left -= 1
        self._step += 1
        return action.astype(np.float32)

    def _push_history(self, obs: np.ndarray) -> None:
        window = self._history[:, self.goal_window :] if self.goal_window else self._history
        if self._step == 0:
            # The first observation fills the window, as the training windows were padded.
            window[:] = obs[:, None]
        else:
            window[:, :-1] = window[:, 1:]
            window[:, -1] = obs

    def act(self, obs: np.ndarray | Mapping[str, np.ndarray]) -> np.ndarray:
        """The action (A,) for one environment's observation: (O,) numbers, or named
        parts {part: one step's value} for a policy over parts."""
        if self.batch_size != 1:
            self.reset(1)
        step = self._one_row
        if step is not None and type(obs) is np.ndarray and obs.shape == (self.obs_dim,):
            return step(obs)
        if self.encoder is not None and isinstance(obs, Mapping):
            return self.act_batch(observations.batched(obs))[0]
        self._refuse_named_parts(obs)
        return self.act_batch(np.asarray(obs, dtype=np.float32)[None])[0]


def _refuse_non_finite(obs: np.ndarray) -> None:
    """One clear line for an observation holding NaN or inf (a sensor's dropout, a
    corrupt object token), which would otherwise turn into actions silently."""
    if not np.isfinite(obs).all():
        where = np.argwhere(~np.isfinite(obs))[0]
        raise UsageError(
            f"the observation holds NaN or inf (number {int(where[-1])}"
            + (f" of row {int(where[0])})" if obs.ndim == 2 else ")")
        )


def refuse_goal_conditioned(policy: Policy, work: str) -> None:
    """One clear line where `work` cannot command a goal-conditioned policy's goals yet."""
    from vqbet_cli.errors import NotAvailableError

    if policy.goal_window:
        raise NotAvailableError(
            f"the policy is goal-conditioned (a goal of {policy.goal_window} observations);"
            f" {work} with commanded goals is not available yet"
        )


def _tensor(images: Any) -> Any:
    """A camera's images as a tensor sharing their memory where they are a numpy array (the
    encoder checks dtype and shape, and says what is wrong)."""
    return (
        torch.from_numpy(np.ascontiguousarray(images)) if isinstance(images, np.ndarray) else images
    )


def _numpy_dtype(dtype: torch.dtype) -> type:
    return np.float32 if dtype == torch.float32 else np.float64
