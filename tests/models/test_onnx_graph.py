"""The onnxruntime backend: the same codes as TorchScript, the normal quantile it lacks, and
how `auto` chooses."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import vqbet_cli
from vqbet_cli.errors import UsageError
from vqbet_cli.models import compiled, onnx_graph
from vqbet_cli.models.compiled import compile_for_inference
from vqbet_cli.models.onnx_graph import OnnxGraph

pytestmark = pytest.mark.skipif(not onnx_graph.available(), reason="the extra `onnx`")


class _Quantile(nn.Module):
    def forward(self, u: torch.Tensor) -> torch.Tensor:
        return torch.special.ndtri(u)


def test_the_exported_normal_quantile_matches_torch_in_the_centre_and_both_tails() -> None:
    u = torch.cat([torch.linspace(1e-6, 1 - 1e-6, 4001), torch.tensor([1e-7, 0.02, 0.98])])
    graph = OnnxGraph(_Quantile(), (u[None],), threads=1)
    got, want = graph(u[None])[0], torch.special.ndtri(u.double()).float()
    np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=2e-6, atol=2e-6)


def _windows(policy, rows: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    mean, std = policy.model.obs_normalizer.mean, policy.model.obs_normalizer.std
    obs = mean + std * torch.randn(rows, policy.obs_window, policy.obs_dim, generator=g)
    return obs.float(), torch.rand(rows, policy.n_random, generator=g), torch.tensor(1.0)


def test_onnxruntime_gives_torchscripts_codes_at_batch_1_and_at_other_batch_sizes() -> None:
    policy = vqbet_cli.load_policy("zoo:pusht", backend="torch")
    module = policy.model.sampling_graph()
    script = compile_for_inference(module, _windows(policy, 1, 0), backend="torch")
    ort = compile_for_inference(module, _windows(policy, 1, 0), backend="onnxruntime")
    for rows, seed in ((1, 1), (1, 2), (7, 3), (3, 4)):  # the any-rows graph serves 7 and 3
        inputs = _windows(policy, rows, seed)
        (a_chunks, a_codes), (b_chunks, b_codes) = script(*inputs), ort(*inputs)
        assert b_chunks.shape == a_chunks.shape and b_codes.dtype == a_codes.dtype
        np.testing.assert_array_equal(b_codes.numpy(), a_codes.numpy())
        np.testing.assert_allclose(b_chunks.numpy(), a_chunks.numpy(), atol=1e-4)


def test_auto_takes_onnxruntime_for_one_row_and_torch_for_a_batch_and_keeps_it() -> None:
    policy = vqbet_cli.load_policy("zoo:pusht")
    assert policy.backend == "auto" and policy.dtype_name == "float32"
    obs = np.zeros(policy.obs_dim, dtype=np.float32)
    policy.act(obs)
    assert policy.active_backend == "onnxruntime" and policy.compiled_graph is not None
    policy.reset(4)
    policy.act_batch(np.zeros((4, policy.obs_dim), dtype=np.float32))
    assert policy.active_backend == "torch"
    policy.keep_rows([2])  # rows dropping out do not move the rest to another backend
    policy.act_batch(np.zeros((1, policy.obs_dim), dtype=np.float32))
    assert policy.active_backend == "torch"
    # float64 always runs TorchScript.
    exact = vqbet_cli.load_policy("zoo:pusht", dtype="float64")
    exact.act(obs)
    assert exact.active_backend == "torch"


def test_a_graph_onnxruntime_cannot_build_falls_back_to_torch_unless_asked_for(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = compiled.compile_for_inference

    def refuse_onnx(module, example, optimize=True, backend="torch"):
        if backend == "onnxruntime":
            raise RuntimeError("no ONNX function for this operator")
        return real(module, example, optimize, backend)

    monkeypatch.setattr("vqbet_cli.models.policy.compile_for_inference", refuse_onnx)
    obs = np.zeros(20, dtype=np.float32)
    auto = vqbet_cli.load_policy("zoo:pusht")
    reference = vqbet_cli.load_policy("zoo:pusht", backend="torch")
    for _ in range(3):
        np.testing.assert_array_equal(auto.act(obs), reference.act(obs))
    assert auto.active_backend == "torch"
    named = vqbet_cli.load_policy("zoo:pusht", backend="onnxruntime")
    with pytest.raises(UsageError, match="onnxruntime cannot run"):
        named.act(obs)


def test_backends_that_cannot_serve_are_refused_in_one_line() -> None:
    with pytest.raises(UsageError, match="unknown inference backend"):
        vqbet_cli.load_policy("zoo:pusht", backend="tensorrt")
    with pytest.raises(UsageError, match="float32 on the CPU"):
        vqbet_cli.load_policy("zoo:pusht", dtype="float64", backend="onnxruntime")


@pytest.mark.parametrize("command", ["eval", "rollout", "deploy", "benchmark"])
@pytest.mark.parametrize(("flag", "value", "message"), [
    ("--backend", "tvm", "unknown inference backend"),
    ("--dtype", "float16", "unknown inference dtype"),
])  # fmt: skip
def test_the_cli_refuses_an_unknown_backend_or_dtype_in_one_line_on_a_busy_machine(
    cli, run_queue, command, flag, value, message
) -> None:
    run_queue(5)  # every core taken: the threads note must not come before the refusal
    extra = {
        "eval": ["--episodes", "1"],
        "rollout": ["--out", "x.zarr"],
        "deploy": ["--robot", "sim"],
    }
    args = ["--policy", "zoo:pusht", *extra.get(command, ["--threads", "2"]), flag, value]
    result = cli(command, *args)
    assert result.code != 0 and result.stderr.count("\n") == 1, result.stderr
    assert message in result.stderr


@pytest.mark.parametrize("name", ["diffusion-t", pytest.param("c-beso", marks=pytest.mark.slow)])
def test_a_diffusion_policy_with_its_normal_noise_runs_on_onnxruntime(name: str) -> None:
    from vqbet_cli.timing.subjects import baseline_policy

    reference = vqbet_cli.load_policy("zoo:pusht")  # the baselines take its backend, auto
    onnx_policy = baseline_policy(name, reference, "cpu", diffusion_steps=2)
    torch_policy = baseline_policy(name, reference, "cpu", diffusion_steps=2)
    torch_policy.backend = "torch"
    torch_policy.model.load_state_dict(onnx_policy.model.state_dict())
    obs = np.linspace(0, 100, onnx_policy.obs_dim, dtype=np.float32)
    for policy in (onnx_policy, torch_policy):
        policy.reset(1)
    got = [onnx_policy.act(obs) for _ in range(3)]
    want = [torch_policy.act(obs) for _ in range(3)]
    assert onnx_policy.active_backend == "onnxruntime" and torch_policy.active_backend == "torch"
    np.testing.assert_allclose(np.stack(got), np.stack(want), rtol=1e-4, atol=1e-4)


def test_act_on_onnxruntime_takes_torchscripts_codes_step_after_step() -> None:
    ort_policy = vqbet_cli.load_policy("zoo:pusht")
    script_policy = vqbet_cli.load_policy("zoo:pusht", backend="torch")
    norm = script_policy.model.obs_normalizer
    rng = np.random.default_rng(0)
    for policy in (ort_policy, script_policy):
        policy.reset(1, keys=[7])
    same = []
    for _ in range(12):
        obs = (norm.mean + norm.std * torch.from_numpy(rng.standard_normal(20))).float()
        a, b = ort_policy.act(obs.numpy()), script_policy.act(obs.numpy())
        same.append(np.array_equal(ort_policy.last_codes, script_policy.last_codes))
        if all(same):  # the same codes so far: the same actions to float32 rounding
            np.testing.assert_allclose(a, b, atol=1e-3)
    # A uniform within float32 rounding of a code's boundary may pick the neighbour.
    assert sum(same) >= 11, same
    assert ort_policy.active_backend == "onnxruntime"
    # The codes are the policy's own: the graph's output buffer is the next step's too.
    codes = ort_policy.last_codes
    ort_policy.act(obs.numpy())
    assert codes is not ort_policy.last_codes


@pytest.mark.parametrize("name", ["zoo:pusht", "zoo:blockpush"])  # chunks of 5 and of 1
def test_act_on_one_row_equals_the_batched_path_across_uniform_blocks_and_resets(name) -> None:
    from vqbet_cli.models.policy import UNIFORM_BLOCK

    fast, general = vqbet_cli.load_policy(name), vqbet_cli.load_policy(name)
    norm = fast.model.obs_normalizer
    rng = np.random.default_rng(1)
    steps = UNIFORM_BLOCK + 20  # past the first block of uniforms
    stream = norm.mean.numpy() + norm.std.numpy() * rng.standard_normal((steps, fast.obs_dim))
    for episode in range(2):
        for policy in (fast, general):
            policy.reset(1, keys=[episode])
        for t, obs in enumerate(stream[: steps if episode == 0 else 30]):
            a = fast.act(obs)  # float64 observations: cast as the batched path casts them
            b = general.act_batch(obs[None].astype(np.float32))[0]
            assert a.dtype == b.dtype == np.float32
            np.testing.assert_array_equal(a, b, err_msg=f"episode {episode} step {t}")
            np.testing.assert_array_equal(fast.last_codes, general.last_codes)
        assert fast._one_row is not None and general._one_row is not None


def test_act_on_one_row_of_a_goal_conditioned_policy_reads_its_commanded_goal() -> None:
    fast, general = (
        vqbet_cli.load_policy("zoo:kitchen-goal"),
        vqbet_cli.load_policy("zoo:kitchen-goal"),
    )
    rng = np.random.default_rng(2)
    goals = rng.standard_normal((2, fast.goal_window, fast.obs_dim)).astype(np.float32)
    obs = rng.standard_normal((6, fast.obs_dim)).astype(np.float32)
    actions = []
    for goal in goals:
        for policy in (fast, general):
            policy.reset(1)
            policy.set_goals(goal[None])
        for o in obs:
            a = fast.act(o)
            np.testing.assert_array_equal(a, general.act_batch(o[None])[0])
        actions.append(a)
    assert not np.array_equal(actions[0], actions[1])  # the goal reaches the graph
    fast.reset(1)
    with pytest.raises(UsageError, match="command a goal first"):
        fast.act(obs[0])  # a reset forgets the goal, and the one-row step with it
