"""Per-step latency of several policies at batch 1, timed in interleaved blocks.

Each method's `act()` (and, for a GPT-based policy, the bare forward pass of its GPT) is
timed in short blocks that take turns with every other method's, rather than one method
after another. On a shared machine whose speed drifts over minutes, a slow spell then
lands on every method alike, so the ratios between methods stay fair even when the
absolute figures move.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch

from vqbet_cli.models.compiled import compile_for_inference
from vqbet_cli.models.gpt import LastFeatures
from vqbet_cli.stats import latency_summary
from vqbet_cli.timing import measure


@dataclass(frozen=True)
class LatencySubject:
    """What is timed for one method: one `act()` on the next observation of a fixed
    stream, and the bare GPT pass when the policy has a GPT."""

    act: Callable[[], Any]
    forward: Callable[[], Any] | None
    # A policy over named parts: one encoder pass over one step's cameras and state.
    encode: Callable[[], Any] | None = None


def latency_subject(policy: Any) -> LatencySubject:
    """A policy's timed calls; resets it to batch 1."""
    stream = measure.policy_observations(policy, measure.WARMUP + measure.LATENCY_CALLS)
    position = itertools.count()
    policy.reset(1)
    measure.command_goals(policy)

    def act() -> None:
        policy.act(stream[next(position) % len(stream)])

    scale = measure.obs_scale(policy.model)
    return LatencySubject(
        act=act, forward=_gpt_forward_call(policy, scale), encode=_encoder_call(policy, stream[0])
    )


def _encoder_call(policy: Any, step: Any) -> Callable[[], Any] | None:
    """One encoder pass of a policy over named parts, on one step, as act() runs it."""
    encoder = policy.encoder
    if encoder is None:
        return None
    frames, state = encoder.split(measure.batch_of([step]), 1)
    images = {camera: torch.from_numpy(value).to(policy.device) for camera, value in frames.items()}
    state_t = torch.from_numpy(state).to(policy.device)
    return lambda: encoder(images, state_t)


def _gpt_forward_call(policy: Any, scale: Any) -> Callable[[], Any] | None:
    """The GPT's pass as sampling runs it (the last position's features; the policy's
    dtype; compiled like its sampling graph when that is on, on the same backend), on one
    fixed window."""
    gpt = getattr(policy.model, "gpt", None)
    if gpt is None:
        return None
    tokens = policy.goal_window + policy.obs_window
    window = torch.from_numpy(measure.observations(policy.obs_dim, tokens, scale))
    with torch.inference_mode():
        normalised = policy.model.obs_normalizer(window[None].to(policy.device, policy.dtype))
        runner: Any = LastFeatures(gpt).eval()
        if policy.fast:
            runner = compile_for_inference(runner, (normalised,), backend=policy.active_backend)
    if hasattr(runner, "bound"):  # onnxruntime: called the way the policy calls its graph
        call = runner.bound([normalised.numpy()])
        return lambda: call()[0]
    return lambda: runner(normalised)


def block_order(names: list[str], round_index: int) -> list[str]:
    """The methods' turn within one round: rotated every round, so that no method always
    follows the same other one (and inherits its cache state)."""
    shift = round_index % len(names) if names else 0
    return names[shift:] + names[:shift]


def interleaved_latency(
    subjects: Mapping[str, LatencySubject],
    on_block: Callable[[], None] | None = None,
) -> dict[str, dict[str, float]]:
    """p50 and p99 of `act()` (ms) for every subject, `gpt_forward_ms_p50` where there
    is a GPT and `encoder_ms_p50` where there are cameras, over `LATENCY_CALLS` calls
    each, in `BLOCKS` rounds of one block per subject; every subject warms up for
    `WARMUP` calls before its first block. `on_block` is called after each block (a
    progress bar's advance)."""
    names = list(subjects)
    block = max(1, measure.LATENCY_CALLS // measure.BLOCKS)
    act_seconds: dict[str, list[float]] = {name: [] for name in names}
    forward_seconds: dict[str, list[float]] = {name: [] for name in names}
    encode_seconds: dict[str, list[float]] = {name: [] for name in names}
    with torch.inference_mode():
        for round_index in range(measure.BLOCKS):
            for name in block_order(names, round_index):
                subject = subjects[name]
                warmup = measure.WARMUP if round_index == 0 else 0
                act_seconds[name] += measure.time_calls(subject.act, block, warmup)
                if subject.forward is not None:
                    forward_seconds[name] += measure.time_calls(subject.forward, block, warmup)
                if subject.encode is not None:
                    encode_seconds[name] += measure.time_calls(subject.encode, block, warmup)
                if on_block is not None:
                    on_block()
    results: dict[str, dict[str, float]] = {}
    for name in names:
        results[name] = latency_summary(act_seconds[name])
        if forward_seconds[name]:
            forward = latency_summary(forward_seconds[name])
            results[name]["gpt_forward_ms_p50"] = forward["latency_ms_p50"]
        if encode_seconds[name]:
            encode = latency_summary(encode_seconds[name])
            results[name]["encoder_ms_p50"] = encode["latency_ms_p50"]
    return results
