"""`load_policy`: a trained policy, ready to act, from a run, a policy folder or the zoo."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vqbet_cli.artifacts.zoo import resolve_policy_path
from vqbet_cli.models.policy import (
    DEFAULT_INFERENCE_BACKEND,
    DEFAULT_INFERENCE_DTYPE,
    Policy,
    SamplingConfig,
    inference_dtype,
)

SAMPLING_FILE = "sampling.yaml"


def default_sampling(root: Path, **overrides: Any) -> SamplingConfig:
    """The sampling a policy folder recommends (its sampling.yaml), then explicit overrides."""
    from vqbet_cli.config import from_dict, load_yaml

    base = load_yaml(root / SAMPLING_FILE) if (root / SAMPLING_FILE).exists() else {}
    base.update({k: v for k, v in overrides.items() if v is not None})
    return from_dict(SamplingConfig, base)


def load_policy(
    path_or_zoo_name: str | Path,
    device: str = "cpu",
    sampling: SamplingConfig | None = None,
    checkpoint: int | str | None = None,
    dtype: str = DEFAULT_INFERENCE_DTYPE,
    backend: str = DEFAULT_INFERENCE_BACKEND,
) -> Policy:
    """Load a trained policy (VQ-BeT with its tokenizer, or a baseline: the method its
    artefact records), checking every file against its manifest.

    Without `sampling`: the folder's recommended sampling (sampling.yaml), else the defaults.
    `checkpoint`: the policy as saved at that training step of a run directory instead, or
    "best": the best one periodic evaluation kept (`vqbet train --eval-every`).
    `dtype`: the inference dtype, "float64" (actions independent of the batch a row shares)
    or "float32" (the default; see INFERENCE_DTYPES). `backend`: where the sampling graph
    runs, "auto", "torch" or "onnxruntime" (see INFERENCE_BACKENDS).
    """
    inference_dtype(dtype)  # an unknown name is refused before anything is read
    from vqbet_cli.artifacts.policy import (
        load_best_model,
        load_checkpoint_model,
        load_policy_folder,
        parse_checkpoint,
    )
    from vqbet_cli.artifacts.runs import locate_data
    from vqbet_cli.artifacts.tokenizer import ensure_code_usage

    root = resolve_policy_path(path_or_zoo_name)
    sampling = sampling or default_sampling(root)
    checkpoint = parse_checkpoint(checkpoint)
    if checkpoint == "best":
        model, info = load_best_model(root)
        where = f"{root}@best"
    elif checkpoint is not None:
        model, info = load_checkpoint_model(root, checkpoint)
        where = f"{root}@step{checkpoint}"
    else:
        model, info = load_policy_folder(root)
        where = str(root)
    if sampling.mask_dead_codes:
        ensure_code_usage(model, root)
    if (data := locate_data(info.get("data"), root)) is not None:
        info = {**info, "data": str(data)}
    return Policy(model, {**info, "path": where}, sampling, device, dtype=dtype, backend=backend)
