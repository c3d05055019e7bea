"""`vqbet benchmark`: latency, throughput and training speed of every method."""

from __future__ import annotations

from typing import Any

import typer

from vqbet_cli.cli.common import (
    BACKEND_HELP,
    DEFAULT_BACKEND,
    DEFAULT_DTYPE,
    DTYPE_HELP,
    err,
    out,
    print_json,
)
from vqbet_cli.cli.threads import use_threads, warn_if_busy_for_timing
from vqbet_cli.models.methods import get_method, method_names

HELP = """Measure per-step latency, batch throughput, training speed and memory of each method.

All methods are measured in this one process, at the observation window, chunk and
observation/action sizes of --policy (a trained VQ-BeT, by default zoo:pusht). The other
methods are built untrained at those shapes: their speed does not depend on their weights.
Every method runs as its policy does: its sampling path as one graph, in --dtype (float32
by default) on --backend (auto: onnxruntime for act() at batch 1 where the extra `onnx` is
installed, TorchScript for batches; each row names the backend it ran on).
Latency is the whole act() at batch 1 (p50, p99 of 500 calls after 50 of warm-up), timed
in 10 rounds in which every method takes a turn of 50 calls, so that a slow spell of a
shared machine lands on all methods alike and their ratios stay fair;
throughput is act_batch at batch 64; training is forward, backward and an AdamW step on
batches of 256 random windows (in --precision), run in a child process whose added peak
memory is reported.
The JSON names the host (CPU model, its vector capability as torch uses it, cores, torch
version, and the GPU on CUDA): timings are comparable only on one machine.
For GPT-based methods the bare forward pass of the GPT is timed too, as sampling runs it
(the last position's features), in blocks alternating with act() (gpt_forward_ms_p50).

Command-line start-up is measured by benchmarks/performance/cli_startup.py.

Example: vqbet benchmark --policy zoo:pusht --methods vqbet,bc,diffusion-t --threads 2 --json"""


def register(app: typer.Typer) -> None:
    app.command("benchmark", help=HELP)(benchmark)


def benchmark(
    policy: str = typer.Option("zoo:pusht", "--policy", help="Run directory or zoo name."),
    methods: str = typer.Option(
        ",".join(method_names()),
        "--methods",
        # The default is named in the help text, which wraps; a default that long is cut.
        help=f"Comma-separated methods (default: every method, {', '.join(method_names())}).",
        show_default=False,
    ),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda, mps or auto."),
    threads: int = typer.Option(None, "--threads", help="torch CPU threads."),
    diffusion_steps: int = typer.Option(
        10, "--diffusion-steps", help="DDIM steps of the diffusion policies at inference."
    ),
    dtype: str = typer.Option(DEFAULT_DTYPE, "--dtype", help=DTYPE_HELP),
    backend: str = typer.Option(DEFAULT_BACKEND, "--backend", help=BACKEND_HELP),
    precision: str = typer.Option(
        "fp32", "--precision", help="Training precision measured: fp32 or bf16 (autocast)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    import torch

    from vqbet_cli.artifacts.loader import load_policy
    from vqbet_cli.console import progress_bar
    from vqbet_cli.errors import UsageError
    from vqbet_cli.timing.host import host_description
    from vqbet_cli.timing.latency import interleaved_latency, latency_subject
    from vqbet_cli.timing.measure import (
        BLOCKS,
        LATENCY_CALLS,
        WARMUP,
        batch_throughput,
        parameter_count,
        training_speed,
    )
    from vqbet_cli.timing.subjects import baseline_policy
    from vqbet_cli.train.precision import check_precision

    names = [m.strip() for m in methods.split(",") if m.strip()]
    for name in names:
        get_method(name)
    names = list(dict.fromkeys(names))
    if "vqbet" not in names:
        names.insert(0, "vqbet")  # the yardstick of every ratio
    if diffusion_steps < 1:
        raise UsageError("--diffusion-steps must be >= 1")
    if threads is not None:  # without it, the busy-machine note comes just before timing
        use_threads(threads, dtype, backend)
    reference = load_policy(policy, device=device, dtype=dtype, backend=backend)
    check_precision(precision, reference.device)
    subjects = {
        name: reference
        if name == "vqbet"
        else baseline_policy(name, reference, device, diffusion_steps)
        for name in names
    }
    host = host_description(reference.device)  # before the timing: how busy the cores were
    warn_if_busy_for_timing()  # once every option is accepted, just before the timing
    with progress_bar("timing act() of every method", BLOCKS * len(names)) as bar:
        latency = interleaved_latency(
            {name: latency_subject(subject) for name, subject in subjects.items()},
            on_block=bar.advance,
        )
    results: dict[str, dict[str, Any]] = {}
    for name, subject in subjects.items():
        err.print(f"measuring throughput and training of {name}", highlight=False)
        row: dict[str, Any] = {"params": parameter_count(subject.model), **latency[name]}
        row["latency_backend"] = subject.active_backend
        if "gpt_forward_ms_p50" in row:
            row["act_over_gpt_forward"] = row["latency_ms_p50"] / row["gpt_forward_ms_p50"]
        row["batch64_actions_per_s"] = batch_throughput(subject)
        row["batch64_backend"] = subject.active_backend
        row.update(training_speed(str(policy), name, device, threads, diffusion_steps, precision))
        results[name] = row
    base = results["vqbet"]
    for row in results.values():
        row["latency_ratio_to_vqbet"] = row["latency_ms_p50"] / base["latency_ms_p50"]
    report = {
        "policy": str(policy),
        "shapes": {
            # With cameras: the features per step the encoder gives the model.
            "obs_dim": reference.obs_dim,
            "action_dim": reference.action_dim,
            "obs_window": reference.obs_window,
            "chunk": reference.chunk,
            # A policy over cameras: their names (its encoder runs in every act()).
            **({"cameras": list(reference.encoder.cameras)} if reference.encoder else {}),
        },
        "device": str(reference.device),
        "host": host,
        "threads": torch.get_num_threads(),
        "diffusion_steps": diffusion_steps,
        "inference_dtype": dtype,
        "inference_backend": backend,
        # How latency was timed: each method's calls split into rounds taken in turn.
        "latency_protocol": {"calls": LATENCY_CALLS, "rounds": BLOCKS, "warmup": WARMUP},
        "train_precision": precision,
        "methods": results,
    }
    if as_json:
        print_json(report)
        return
    _print_table(report)


def _host_line(host: dict[str, Any]) -> str:
    gpu = f", {host['gpu']}" if "gpu" in host else ""
    return f"{host['cpu']} ({host['cpu_capability']}, {host['cores']} cores){gpu}"


def _print_table(report: dict[str, Any]) -> None:
    from rich.table import Table

    shapes = report["shapes"]
    table = Table(
        "method",
        "params",
        "act p50 ms",
        "act p99 ms",
        "x vqbet",
        "batch-64 actions/s",
        "train samples/s",
        "train peak MB",
        title=(
            f"{report['policy']} shapes (obs {shapes['obs_dim']} x {shapes['obs_window']},"
            f" chunk {shapes['chunk']} x {shapes['action_dim']}), {report['device']}"
            f" {report['inference_dtype']},"
            f" {report['threads']} threads; {_host_line(report['host'])}"
        ),
    )
    for name, row in report["methods"].items():
        table.add_row(
            name,
            f"{row['params']:,}",
            f"{row['latency_ms_p50']:.2f}",
            f"{row['latency_ms_p99']:.2f}",
            f"{row['latency_ratio_to_vqbet']:.1f}",
            f"{row['batch64_actions_per_s']:,.0f}",
            f"{row['train_samples_per_s']:,.0f}",
            f"{row['train_peak_mb']:.0f}",
        )
    out.print(table)
    vq = report["methods"]["vqbet"]
    if "gpt_forward_ms_p50" in vq:
        out.print(
            f"vqbet: bare GPT forward p50 {vq['gpt_forward_ms_p50']:.2f} ms; whole act()"
            f" {vq['act_over_gpt_forward']:.2f}x of it",
            highlight=False,
        )
    if "encoder_ms_p50" in vq:
        out.print(
            f"vqbet: one encoder pass (every camera and the state, one step) p50 "
            f"{vq['encoder_ms_p50']:.2f} ms",
            highlight=False,
        )
