"""The policy artefact (`policy/`, `policy/best/`, a checkpoint's policy): save, load, export.

VQ-BeT's policy loads with the tokenizer beside it, checked by hash; a baseline's
records its method and config instead.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from vqbet_cli.artifacts.checkpoint import AVERAGED_FILE
from vqbet_cli.artifacts.files import (
    atomic_directory,
    atomic_write_text,
    load_tensors,
    read_manifest,
    save_tensors,
    write_manifest,
)
from vqbet_cli.artifacts.logs import read_log
from vqbet_cli.artifacts.runs import (
    POLICY,
    TOKENIZER,
    load_run_config,
    locate_data,
    observed_demonstrations,
)
from vqbet_cli.artifacts.tokenizer import load_tokenizer, run_tokenizer
from vqbet_cli.config import (
    GoalConfig,
    ObservationConfig,
    RunConfig,
    VQBeTConfig,
    dump_yaml,
    from_dict,
    load_yaml,
    to_dict,
)
from vqbet_cli.data.demonstrations import Demonstrations
from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.models.methods import Method, build_model, get_method
from vqbet_cli.models.tokenizer import ActionTokenizer

# policy/best/: the best policy `train --eval-every` evaluated; `load_policy(checkpoint="best")`.
BEST = "best"


def _policy_spec(model: torch.nn.Module, demos: Demonstrations, cfg: RunConfig) -> dict:
    """A policy artefact's config.yaml; VQ-BeT's carries no method key (absent = vqbet).
    A policy with cameras records its observation spec: the parts, their per-step shapes,
    the encoder and the state parts' width."""
    method = get_method(cfg.method)
    if method.needs_tokenizer:
        spec = {"policy": to_dict(model.cfg), "obs_dim": model.obs_dim}
    else:
        spec = {
            "method": method.name,
            method.section: to_dict(method.config(cfg)),
            "obs_dim": model.obs_dim,
            "action_dim": model.action_dim,
        }
    if cfg.observation.has_cameras:
        spec["observation"] = to_dict(cfg.observation)
        spec["parts"] = _parts(demos)
        spec["state_dim"] = demos.obs_dim
    if cfg.observation.has_tokens:
        spec["observation"] = to_dict(cfg.observation)
    if cfg.goal.conditioned:
        spec["goal"] = to_dict(cfg.goal)
    return {**spec, "env": demos.env, "fps": None, "train": to_dict(cfg.train)}


def save_policy(
    folder: Path,
    model: torch.nn.Module,
    metrics: dict[str, Any],
    demos: Demonstrations,
    tokenizer_hash: str | None,
    cfg: RunConfig,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write a policy artefact in `folder`; `extra` adds fields to its manifest.

    `tokenizer_hash`: the VQ-BeT policy's tokenizer; None for a method without one, whose
    manifest names its method instead."""
    folder.mkdir(parents=True, exist_ok=True)
    save_tensors(folder / "weights.safetensors", model.state_dict())
    atomic_write_text(folder / "config.yaml", dump_yaml(_policy_spec(model, demos, cfg)))
    atomic_write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    link = (
        {"tokenizer_hash": tokenizer_hash}
        if get_method(cfg.method).needs_tokenizer
        else {"method": cfg.method}
    )
    write_manifest(
        folder,
        "policy",
        {
            **link,
            "data": demos.path,
            "data_fingerprint": demos.fingerprint,
            # What the policy observes: each named part's per-step shape (cameras first).
            **({"observation": _parts(demos)} if cfg.observation.has_cameras else {}),
            # A goal-conditioned policy: the goal window and where training took goals from.
            **({"goal": to_dict(cfg.goal)} if cfg.goal.conditioned else {}),
            **(extra or {}),
        },
    )


def _parts(demos: Demonstrations) -> dict[str, list[int]]:
    return {key: list(shape) for key, shape in demos.parts.items()}


def saved_method(folder: Path) -> Method:
    """The method a policy artefact was trained with (its config's `method`, else vqbet)."""
    path = Path(folder) / "config.yaml"
    spec = load_yaml(path) if path.exists() else {}
    return get_method(spec.get("method", "vqbet"))


def load_policy_model(
    folder: Path, tok: ActionTokenizer | None = None, tokenizer_hash: str | None = None
) -> tuple[torch.nn.Module, dict[str, Any]]:
    """A policy artefact, verified against its manifest; VQ-BeT's needs its tokenizer."""
    manifest = read_manifest(folder, "policy")
    spec = load_yaml(Path(folder) / "config.yaml")
    method = get_method(spec.get("method", "vqbet"))
    if method.needs_tokenizer:
        if tok is None or tokenizer_hash is None:
            raise ArtifactError(f"{folder}: a {method.name} policy needs its tokenizer")
        if manifest.get("tokenizer_hash") != tokenizer_hash:
            raise ArtifactError(
                f"{folder}: trained with tokenizer {str(manifest.get('tokenizer_hash'))[:12]},"
                f" not the one beside it ({tokenizer_hash[:12]})"
            )
        mcfg, action_dim = from_dict(VQBeTConfig, spec["policy"]), tok.action_dim
    else:
        mcfg = from_dict(method.config_class, spec.get(method.section))
        action_dim = int(spec["action_dim"])
    observation = from_dict(ObservationConfig, spec.get("observation"))
    goal = from_dict(GoalConfig, spec.get("goal"))
    obs_dim = int(spec.get("state_dim", spec["obs_dim"]))
    model = build_model(method, mcfg, observation, obs_dim, action_dim, None, tok, goal.window)
    try:
        model.load_state_dict(load_tensors(Path(folder) / "weights.safetensors"))
    except RuntimeError as exc:
        raise ArtifactError(f"{folder}: weights do not fit its config ({exc})") from exc
    model.eval()
    return model, {**manifest, "env": spec.get("env")}


def load_checkpoint_model(run: Path, step: int) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The policy as it was at checkpoint `step` of a run (finished or still training)."""
    from vqbet_cli.data.store import EpisodeStore

    folder = Path(run) / POLICY / "checkpoints" / f"step_{step:07d}"
    if not (folder / "model.safetensors").exists():
        kept = sorted(p.name for p in (Path(run) / POLICY / "checkpoints").glob("step_*"))
        raise ArtifactError(
            f"{run}: no policy checkpoint at step {step} (kept: {', '.join(kept) or 'none'})"
        )
    cfg = load_run_config(run)
    method = get_method(cfg.method)
    # A run that keeps a weight average is evaluated and saved as that average.
    weights = folder / AVERAGED_FILE
    tensors = load_tensors(weights if weights.exists() else folder / "model.safetensors")
    from vqbet_cli.envs.registry import camera_env

    cameras = cfg.observation.has_cameras
    # An EncodedModel's or a TokenModel's method model sits under "model.".
    inner = "model." if cameras or cfg.observation.has_tokens else ""
    if cfg.observation.has_tokens:
        from vqbet_cli.models.tokens import token_layout

        obs_dim = token_layout(cfg.observation.tokens).width
    else:
        obs_key = "encoder.state_normalizer.mean" if cameras else "obs_normalizer.mean"
        obs_dim = int(tensors[obs_key].shape[0])
    data = locate_data(cfg.data, run)
    env = EpisodeStore.open(data).env if data is not None else None
    info: dict[str, Any] = {"env": camera_env(env) if cameras else env, "checkpoint": step}
    if data is not None:  # the training data, for evaluations to compare outcomes with
        info["data"] = str(data)
    tok = None
    if method.needs_tokenizer:
        tok, tok_manifest = run_tokenizer(run)
        action_dim = tok.action_dim
        info["tokenizer_hash"] = tok_manifest["content_hash"]
        if tok_manifest.get("data_fingerprint"):  # the same data trains both stages
            info["data_fingerprint"] = tok_manifest["data_fingerprint"]
    else:
        action_dim = int(tensors[f"{inner}action_normalizer.mean"].shape[0])
        info["method"] = method.name
    if cfg.goal.conditioned:  # as a finished policy's manifest records it
        info["goal"] = to_dict(cfg.goal)
    mcfg = method.config(cfg)
    model = build_model(
        method, mcfg, cfg.observation, obs_dim, action_dim, None, tok, cfg.goal.window
    )
    try:
        model.load_state_dict(tensors)
    except RuntimeError as exc:
        raise ArtifactError(f"{folder}: weights do not fit the run's config ({exc})") from exc
    return model.eval(), info


def parse_checkpoint(value: int | str | None) -> int | str | None:
    """A checkpoint as users name it: a training step, "best", or None for the last policy."""
    if value is None or value == BEST:
        return value
    try:
        step = int(value)
    except (TypeError, ValueError):
        raise UsageError(f"checkpoint must be a training step or '{BEST}', not '{value}'") from None
    if step < 1:
        raise UsageError(f"checkpoint must be a training step (>= 1) or '{BEST}', not {step}")
    return step


def load_best_model(root: Path) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The best policy periodic evaluation kept (`policy/best/`), with its tokenizer."""
    folder = Path(root) / POLICY / BEST
    if not (folder / "manifest.json").exists():
        raise ArtifactError(
            f"{root}: has no best policy (no {POLICY}/{BEST}/); train with --eval-every to keep one"
        )
    if saved_method(folder).needs_tokenizer:
        tok, tok_manifest = load_tokenizer(Path(root) / TOKENIZER)
        model, info = load_policy_model(folder, tok, tok_manifest["content_hash"])
    else:
        model, info = load_policy_model(folder)
    return model, {**info, "checkpoint": BEST}


def load_policy_folder(root: Path) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The final policy of a run or policy folder (`policy/`, and `tokenizer/` for VQ-BeT)."""
    if not (Path(root) / POLICY / "manifest.json").exists():
        raise ArtifactError(f"{root}: has no trained policy (no {POLICY}/manifest.json)")
    if not saved_method(Path(root) / POLICY).needs_tokenizer:
        return load_policy_model(Path(root) / POLICY)
    if not (Path(root) / TOKENIZER / "manifest.json").exists():
        raise ArtifactError(f"{root}: has no tokenizer (no {TOKENIZER}/manifest.json)")
    tok, tok_manifest = load_tokenizer(Path(root) / TOKENIZER)
    return load_policy_model(Path(root) / POLICY, tok, tok_manifest["content_hash"])


def _step_metrics(run: Path, step: int, model: torch.nn.Module, cfg: RunConfig) -> dict[str, Any]:
    """The metrics.json of a policy whose training stopped at `step` (its log line as final)."""
    rows = read_log(Path(run) / POLICY / "log.jsonl")
    at_step = next((r for r in rows if r["step"] == step), {})
    return {
        "training": {
            "steps": step,
            "seconds": at_step.get("elapsed_s"),
            "samples_per_s": at_step.get("samples_per_s"),
            "of_steps": cfg.train.steps,
        },
        "final": {k: v for k, v in at_step.items() if k not in ("step", "elapsed_s")},
        "params": sum(p.numel() for p in model.parameters()),
    }


def write_step_policy(
    run: Path,
    step: int,
    folder: Path,
    model: torch.nn.Module,
    demos: Demonstrations,
    tokenizer_hash: str | None,
    cfg: RunConfig,
    evaluation: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write `model`, as it is at training `step`, as a policy artefact in `folder`, replacing
    it atomically; `evaluation` (an evals.jsonl record) goes in its metrics and manifest."""
    metrics = _step_metrics(run, step, model, cfg)
    extra: dict[str, Any] = {"step": step}
    if evaluation is not None:
        metrics["evaluation"] = evaluation
        extra.update(metric=evaluation["metric"], value=evaluation["value"])
    with atomic_directory(Path(folder), force=True) as tmp:
        save_policy(tmp, model, metrics, demos, tokenizer_hash, cfg, extra)
    return metrics


def save_checkpoint_policy(run: Path, step: int | str, folder: Path) -> dict[str, Any]:
    """Write the policy of checkpoint `step` as a policy artefact in `folder`, the same as
    training would have written had it stopped at that step (its log line as metrics).

    `step` "best": the best evaluated policy (`policy/best/`), copied as it is.
    """
    import shutil

    if parse_checkpoint(step) == BEST:
        source = Path(run) / POLICY / BEST
        load_best_model(run)  # verified, and refused with a clear message when absent
        with atomic_directory(Path(folder), force=True) as tmp:
            shutil.copytree(source, tmp, dirs_exist_ok=True)
        return json.loads((Path(folder) / "metrics.json").read_text())
    model, _ = load_checkpoint_model(run, int(step))
    cfg = load_run_config(run)
    tok_hash = None
    if get_method(cfg.method).needs_tokenizer:
        tok_hash = read_manifest(Path(run) / TOKENIZER, "tokenizer")["content_hash"]
    return write_step_policy(
        run, int(step), folder, model, observed_demonstrations(cfg), tok_hash, cfg
    )


def best_step(folder: Path) -> int | None:
    """The training step of the policy kept in `folder` (policy/best/), or None."""
    if not (Path(folder) / "manifest.json").exists():
        return None
    return read_manifest(folder, "policy", verify=False).get("step")
