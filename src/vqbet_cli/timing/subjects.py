"""The policies `vqbet benchmark` measures: a trained VQ-BeT and every other method built
at the same observation window, chunk and observation/action sizes."""

from __future__ import annotations

from typing import Any

from vqbet_cli.models.methods import get_method
from vqbet_cli.models.policy import Policy, SamplingConfig

METHOD_ORDER = ("vqbet", "bet", "bc", "diffusion-c", "diffusion-t")


def baseline_policy(name: str, reference: Policy, device: str, diffusion_steps: int) -> Policy:
    """`name` built untrained at the reference policy's shapes and inference dtype: speed
    and memory do not depend on the weights (normalisers stay at identity, BeT's bins at
    zero)."""
    from vqbet_cli.config import from_dict

    method = get_method(name)
    fields: dict[str, Any] = {"obs_window": reference.obs_window, "chunk": reference.chunk}
    if name.startswith("diffusion"):
        fields.update(
            backbone="conv" if name == "diffusion-c" else "transformer",
            scheduler="ddim",
            inference_steps=diffusion_steps,
        )
    cfg = from_dict(method.config_class(), fields)
    if hasattr(cfg, "validate"):
        cfg.validate()
    model = method.build(cfg, reference.obs_dim, reference.action_dim, None, None)
    # Every method predicts at every step, so a step's latency is one prediction's cost
    # (receding horizon would hide a diffusion prediction behind the steps that reuse it).
    sampling = SamplingConfig(chunk_mode="average")
    info = {"env": reference.env, "method": name}
    return Policy(model, info, sampling, device, dtype=reference.dtype_name)


def subject_policy(policy_path: str, name: str, device: str, diffusion_steps: int) -> Policy:
    """The policy measured for `name`: the trained VQ-BeT itself, or a baseline at its
    shapes."""
    from vqbet_cli.artifacts.loader import load_policy

    reference = load_policy(policy_path, device=device)
    if name == "vqbet":
        return reference
    return baseline_policy(name, reference, device, diffusion_steps)
