"""The policies `vqbet benchmark` measures: a trained VQ-BeT and every other method built
at the same observation window, chunk and observation/action sizes."""

from __future__ import annotations

from typing import Any

from vqbet_cli.config import DiffusionConfig, from_dict
from vqbet_cli.models.methods import build_model, get_method
from vqbet_cli.models.policy import Policy, SamplingConfig


def baseline_policy(name: str, reference: Policy, device: str, diffusion_steps: int) -> Policy:
    """`name` built untrained at the reference policy's shapes and inference dtype: speed
    and memory do not depend on the weights (normalisers stay at identity, BeT's bins at
    zero)."""
    method = get_method(name)
    fields: dict[str, Any] = {"obs_window": reference.obs_window, "chunk": reference.chunk}
    if method.config_class is DiffusionConfig:
        fields.update(scheduler="ddim", inference_steps=diffusion_steps)
    cfg = method.checked(from_dict(method.config_class, fields))  # the backbone by its name
    if reference.encoder is None:
        model = method.build(
            cfg, reference.obs_dim, reference.action_dim, None, None, reference.goal_window
        )
    else:  # behind the same cameras and state parts as the reference
        model = build_model(
            method,
            cfg,
            reference.encoder.config,
            reference.encoder.state_dim,
            reference.action_dim,
            None,
            None,
        )
    # Every method predicts at every step, so a step's latency is one prediction's cost
    # (receding horizon would hide a diffusion prediction behind the steps that reuse it).
    sampling = SamplingConfig(chunk_mode="average")
    info = {"env": reference.env, "method": name}
    return Policy(
        model, info, sampling, device, dtype=reference.dtype_name, backend=reference.backend
    )


def subject_policy(policy_path: str, name: str, device: str, diffusion_steps: int) -> Policy:
    """The policy measured for `name`: the trained VQ-BeT itself, or a baseline at its
    shapes."""
    from vqbet_cli.artifacts.loader import load_policy

    reference = load_policy(policy_path, device=device)
    if name == "vqbet":
        return reference
    return baseline_policy(name, reference, device, diffusion_steps)
