"""The two training stages and the artefacts they write.

Stage 1 (`vq`) learns the action tokenizer and writes `tokenizer/`; stage 2 (`gpt`) loads
that tokenizer frozen, checks its hash against the run's record, and writes `policy/`.
The baselines (`RunConfig.method`, see models/methods.py) have no tokenizer: they train
only stage 2, and their `policy/` records the method and its config instead of a
tokenizer hash.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vqbet_cli.artifacts import (
    atomic_directory,
    atomic_write_text,
    load_tensors,
    read_manifest,
    save_tensors,
    write_manifest,
)
from vqbet_cli.config import (
    PolicyConfig,
    RunConfig,
    TokenizerConfig,
    dump_yaml,
    from_dict,
    load_yaml,
    to_dict,
)
from vqbet_cli.errors import ArtifactError, DataError, UsageError
from vqbet_cli.models.methods import FitData, Method, get_method
from vqbet_cli.models.tokenizer import ActionTokenizer
from vqbet_cli.models.vqbet import VQBeT
from vqbet_cli.train.average import WeightAverage
from vqbet_cli.train.checkpoint import AVERAGED_FILE
from vqbet_cli.train.data import (
    BatchSampler,
    Demonstrations,
    chunk_indices,
    episode_pool,
    load_demonstrations,
    policy_indices,
    split_episodes,
    step_windows,
)
from vqbet_cli.train.loop import LoopResult, read_log, train_loop
from vqbet_cli.train.precision import autocast, check_precision
from vqbet_cli.train.runs import (
    POLICY,
    TOKENIZER,
    load_run_config,
    locate_data,
    update_run_manifest,
)
from vqbet_cli.train.targets import fixed_target_tables

# tokenizer/code_usage.safetensors: how often each code combination occurs in the data.
CODE_USAGE = "code_usage.safetensors"
# policy/best/: the best policy `train --eval-every` evaluated; `load_policy(checkpoint="best")`.
BEST = "best"


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UsageError("--device cuda: no CUDA device is available on this machine")
    if name == "mps" and not (
        getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()
    ):
        raise UsageError("--device mps: no MPS device is available on this machine")
    if name not in ("cpu", "cuda", "mps"):
        raise UsageError(f"unknown device '{name}' (cpu, cuda, mps or auto)")
    return torch.device(name)


# ----- stage 1: the tokenizer ---------------------------------------------------------------
def tokenizer_chunks(demos: Demonstrations, episodes: np.ndarray, chunk: int) -> np.ndarray:
    idx = chunk_indices(demos.episode_ends, step_windows(demos.episode_ends, episodes), chunk)
    return demos.actions[idx]  # (N, n, A)


@torch.no_grad()
def tokenizer_metrics(tok: ActionTokenizer, chunks: np.ndarray) -> dict[str, Any]:
    """Reconstruction L1 in action units and codebook usage on `chunks` (N, n, A)."""
    tok.eval()
    x = torch.from_numpy(chunks)
    codes = tok.encode(x)
    recon = tok.to_actions(tok.decode(codes))
    per_layer = []
    for layer in range(codes.shape[1]):
        counts = torch.bincount(codes[:, layer], minlength=tok.cfg.codebook_size).double()
        p = counts / counts.sum()
        entropy = -(p[p > 0] * p[p > 0].log()).sum()
        per_layer.append(
            {"codes_used": int((counts > 0).sum()), "perplexity": float(entropy.exp())}
        )
    combos = torch.unique(codes, dim=0).shape[0]
    return {
        "chunks": int(len(chunks)),
        "recon_l1": float((recon - x).abs().mean()),
        "recon_l1_per_dim": (recon - x).abs().mean(dim=(0, 1)).tolist(),
        "layers": per_layer,
        "distinct_code_combinations": int(combos),
    }


def train_tokenizer(
    run: Path, cfg: RunConfig, device: str = "cpu", resume: bool = False
) -> dict[str, Any]:
    """Train the tokenizer on the run's data and write `run/tokenizer/`."""
    tcfg = cfg.tokenizer
    demos = load_demonstrations(cfg.data)
    out = Path(run) / TOKENIZER
    if resume:
        kept = finished_tokenizer_metrics(out, cfg, demos)
        if kept is not None:  # nothing left to train: leave its files as they are
            record_tokenizer(run, cfg, demos)
            return kept
    train_eps, hold_eps = tokenizer_split(demos, cfg)
    chunks = tokenizer_chunks(demos, train_eps, tcfg.chunk)
    torch.manual_seed(tcfg.seed)
    dev = resolve_device(device)
    tok = ActionTokenizer(tcfg, demos.action_dim)
    tok.normalizer.load_state_dict(_fit_normalizer(demos.actions[_episode_rows(demos, train_eps)]))
    tok.to(dev)
    data = torch.from_numpy(chunks).to(dev)
    sampler = BatchSampler(len(chunks), min(tcfg.batch_size, len(chunks)), tcfg.seed)
    vq_gen = torch.Generator().manual_seed(tcfg.seed + 1)
    optimizer = torch.optim.AdamW(
        list(tok.encoder.parameters()) + list(tok.decoder.parameters()),
        lr=tcfg.lr,
        weight_decay=tcfg.weight_decay,
    )

    def step(idx: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        loss, info = tok(data[idx], generator=vq_gen)
        return loss, {
            "loss": float(loss.detach()),
            "l1_norm": float(info["l1_norm"]),
            "commitment": float(info["commitment"]),
        }

    result = train_loop(
        model=tok,
        optimizer=optimizer,
        sampler=sampler,
        step_fn=step,
        steps=tcfg.steps,
        lr=tcfg.lr,
        warmup=min(100, tcfg.steps // 10),
        grad_clip=0.0,
        checkpoint_dir=out / "checkpoints",
        checkpoint_every=max(1, tcfg.steps // 4),
        log_path=out / "log.jsonl",
        log_every=50,
        resume=resume,
        description="tokenizer",
        generators={"codebooks": vq_gen},
    )
    tok.cpu()
    tok.eval()
    tok.combo_counts = tok.count_combinations(tok.encode(torch.from_numpy(chunks)))
    metrics = {"train": tokenizer_metrics(tok, chunks), "training": _loop_summary(result)}
    if len(hold_eps):
        metrics["holdout"] = tokenizer_metrics(tok, tokenizer_chunks(demos, hold_eps, tcfg.chunk))
        metrics["holdout_episodes"] = hold_eps.tolist()
    save_tokenizer(out, tok, metrics, demos)
    record_tokenizer(run, cfg, demos)
    return metrics


def record_tokenizer(run: Path, cfg: RunConfig, demos: Demonstrations) -> None:
    """Record the run's tokenizer (its hash) in the run manifest, with no policy yet.

    Left as it is when it already records it: a resumed run whose tokenizer is finished
    keeps its policy. A run killed after writing its tokenizer and before recording it
    gets the record here, or its policy stage would refuse the tokenizer."""
    manifest = read_manifest(Path(run) / TOKENIZER, "tokenizer")
    recorded = {}
    if (Path(run) / "manifest.json").exists():
        recorded = read_manifest(run, "run", verify=False)
    if recorded.get("tokenizer_hash") == manifest["content_hash"]:
        return
    update_run_manifest(
        run,
        data=str(cfg.data),
        data_fingerprint=demos.fingerprint,
        tokenizer_hash=manifest["content_hash"],
        policy_hash=None,
    )


def finished_tokenizer_metrics(
    folder: Path, cfg: RunConfig, demos: Demonstrations
) -> dict[str, Any] | None:
    """The metrics of a tokenizer artefact that already holds what `cfg` asks for (same
    config, same data, every step trained), or None when it must be (re)trained."""
    try:
        manifest = read_manifest(folder, "tokenizer")
        spec = load_yaml(folder / "config.yaml")
        metrics = json.loads((folder / "metrics.json").read_text())
    except (ArtifactError, UsageError, OSError, ValueError):
        return None
    same = (
        spec.get("tokenizer") == to_dict(cfg.tokenizer)
        and manifest.get("data_fingerprint") == demos.fingerprint
        and metrics.get("training", {}).get("steps", -1) >= cfg.tokenizer.steps
    )
    return metrics if same else None


def tokenizer_split(demos: Demonstrations, cfg: RunConfig) -> tuple[np.ndarray, np.ndarray]:
    """The episodes a run's tokenizer trains on and those it holds out, from its pool."""
    pool = episode_pool(demos.n_episodes, cfg.data_fraction, cfg.train.seed)
    tcfg = cfg.tokenizer
    return split_episodes(demos.n_episodes, tcfg.holdout_fraction, tcfg.seed, pool)


def code_usage_from_data(tok: ActionTokenizer, cfg: RunConfig) -> torch.Tensor:
    """Code-combination counts of a tokenizer over its run's training chunks, for a
    tokenizer artefact made before they were recorded."""
    demos = load_demonstrations(cfg.data)
    chunks = tokenizer_chunks(demos, tokenizer_split(demos, cfg)[0], tok.cfg.chunk)
    tok.eval()
    return tok.count_combinations(tok.encode(torch.from_numpy(chunks).to(torch.float32)))


def ensure_code_usage(model: torch.nn.Module, root: Path) -> None:
    """Give a VQ-BeT policy's tokenizer its code-combination counts where its artefact
    predates them, counted from the data it was trained on, when that data is here and
    still the same (its fingerprint). Otherwise leave it: masking then refuses clearly."""
    from vqbet_cli.data.store import EpisodeStore

    tok = getattr(model, "tokenizer", None)
    if tok is None or tok.combo_counts is not None:
        return
    manifest = read_manifest(Path(root) / TOKENIZER, "tokenizer", verify=False)
    data = manifest.get("data")
    if not data or not Path(data).exists():
        return
    if EpisodeStore.open(data).fingerprint() != manifest.get("data_fingerprint"):
        return
    tok.combo_counts = code_usage_from_data(tok, load_run_config(root))


def _episode_rows(demos: Demonstrations, episodes: np.ndarray) -> np.ndarray:
    """Global step indices of the chosen episodes (the normalisers see training data only)."""
    windows = step_windows(demos.episode_ends, episodes)
    return demos.episode_starts[windows[:, 0]] + windows[:, 1]


def _fit_normalizer(values: np.ndarray) -> dict[str, torch.Tensor]:
    from vqbet_cli.models.normalize import Normalizer

    return Normalizer.fit(values).state_dict()


def _loop_summary(result: LoopResult) -> dict[str, float]:
    return {
        "steps": result.steps,
        "seconds": round(result.seconds, 2),
        "samples_per_s": round(result.samples_per_s, 1),
    }


def save_tokenizer(
    folder: Path, tok: ActionTokenizer, metrics: dict[str, Any], demos: Demonstrations
) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    state = tok.state_dict()
    save_tensors(
        folder / "weights.safetensors",
        {k: v for k, v in state.items() if not k.startswith("normalizer.")},
    )
    save_tensors(
        folder / "normalizer.safetensors",
        {k[len("normalizer.") :]: v for k, v in state.items() if k.startswith("normalizer.")},
    )
    if tok.combo_counts is not None:
        save_tensors(folder / CODE_USAGE, {"combo_counts": tok.combo_counts})
    atomic_write_text(
        folder / "config.yaml",
        dump_yaml({"tokenizer": to_dict(tok.cfg), "action_dim": tok.action_dim}),
    )
    atomic_write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_manifest(folder, "tokenizer", {"data": demos.path, "data_fingerprint": demos.fingerprint})


def load_tokenizer(folder: Path) -> tuple[ActionTokenizer, dict[str, Any]]:
    """A tokenizer artefact, verified against its manifest."""
    manifest = read_manifest(folder, "tokenizer")
    spec = load_yaml(Path(folder) / "config.yaml")
    tok = ActionTokenizer(from_dict(TokenizerConfig, spec["tokenizer"]), int(spec["action_dim"]))
    state = load_tensors(Path(folder) / "weights.safetensors")
    state.update(
        {
            f"normalizer.{k}": v
            for k, v in load_tensors(Path(folder) / "normalizer.safetensors").items()
        }
    )
    try:
        tok.load_state_dict(state)
    except RuntimeError as exc:
        raise ArtifactError(f"{folder}: weights do not fit its config ({exc})") from exc
    if (Path(folder) / CODE_USAGE).exists():  # older tokenizers lack it
        counts = load_tensors(Path(folder) / CODE_USAGE).get("combo_counts")
        if counts is None or counts.shape != (tok.cfg.codebook_size**tok.cfg.layers,):
            raise ArtifactError(f"{folder}/{CODE_USAGE}: does not fit the tokenizer's codebooks")
        tok.combo_counts = counts
    tok.eval()
    return tok, manifest


# ----- stage 2: the policy ------------------------------------------------------------------
def run_tokenizer(run: Path) -> tuple[ActionTokenizer, dict[str, Any]]:
    """The run's tokenizer, refused unless its hash is the one the run recorded."""
    folder = Path(run) / TOKENIZER
    if not (folder / "manifest.json").exists():
        raise ArtifactError(
            f"{run}: the run has no tokenizer; train it first "
            "(`vqbet train --stage vq` or `vqbet tokenize`)"
        )
    tok, manifest = load_tokenizer(folder)
    recorded = read_manifest(run, "run", verify=False).get("tokenizer_hash")
    if recorded != manifest["content_hash"]:
        raise ArtifactError(
            f"{folder}: its hash {manifest['content_hash'][:12]} is not the one "
            f"the run recorded ({str(recorded)[:12]}); retrain the tokenizer"
        )
    return tok, manifest


def fit_data(demos: Demonstrations, episodes: np.ndarray, chunk: int) -> FitData:
    """What a policy fits before training, from the chosen (training) episodes."""
    rows = _episode_rows(demos, episodes)
    return FitData(
        obs=demos.obs[rows],
        actions=demos.actions[rows],
        chunks=tokenizer_chunks(demos, episodes, chunk),
    )


def method_chunk(method: Method, mcfg: Any, tok: ActionTokenizer | None) -> int:
    """The action chunk length a method predicts: its tokenizer's, else its config's."""
    return tok.cfg.chunk if tok is not None else int(mcfg.chunk)


def train_policy(
    run: Path, cfg: RunConfig, device: str = "cpu", resume: bool = False
) -> dict[str, Any]:
    """Train the run's policy (`cfg.method`; VQ-BeT with its frozen tokenizer, or a
    baseline) on the run's data and write `run/policy/`."""
    tcfg = cfg.train
    method = get_method(cfg.method)
    mcfg = method.config(cfg)
    tok, tok_hash = None, None
    if method.needs_tokenizer:
        tok, tok_manifest = run_tokenizer(run)
        tok_hash = tok_manifest["content_hash"]
    demos = load_demonstrations(cfg.data)
    if tok is not None and demos.action_dim != tok.action_dim:
        raise DataError(
            f"{cfg.data}: actions have {demos.action_dim} dimensions, the run's "
            f"tokenizer was trained on {tok.action_dim}"
        )
    from vqbet_cli.models.policy import default_sampling
    from vqbet_cli.train.evaluation import PeriodicEvaluation, evaluation_env

    if tcfg.eval_every:
        evaluation_env(demos.env)  # refused now rather than at the first evaluation
    pool = episode_pool(demos.n_episodes, cfg.data_fraction, tcfg.seed)
    train_eps, _ = split_episodes(demos.n_episodes, tcfg.holdout_fraction, tcfg.seed, pool)
    if (warning := _config_warning(demos, train_eps, mcfg)) is not None:
        from vqbet_cli.console import err

        err.print(warning, highlight=False)
    windows = step_windows(demos.episode_ends, train_eps)
    chunk = method_chunk(method, mcfg, tok)
    obs_idx, act_idx = policy_indices(demos.episode_ends, windows, mcfg.obs_window, chunk)
    fit = fit_data(demos, train_eps, chunk)
    dev = resolve_device(device)
    check_precision(tcfg.precision, dev)
    torch.manual_seed(tcfg.seed)
    model = method.build(mcfg, demos.obs_dim, demos.action_dim, fit, tok)
    model.to(dev)
    if tok is not None:
        tok.to(dev)
    obs_t = torch.from_numpy(demos.obs).to(dev)
    act_t = torch.from_numpy(demos.actions).to(dev)
    obs_idx_t, act_idx_t = torch.from_numpy(obs_idx).to(dev), torch.from_numpy(act_idx).to(dev)
    sampler = BatchSampler(len(windows), tcfg.batch_size, tcfg.seed)
    optimizer = _policy_optimizer(model, tcfg.lr, tcfg.weight_decay)
    out = Path(run) / POLICY
    # A method that trains with a moving average of its weights (Diffusion Policy) is
    # evaluated and saved as that average.
    average = weight_average(model, mcfg)
    trained = model if average is None else average.model

    # The frozen parts' view of every target (VQ-BeT's codes), once instead of every step.
    targets, target_index = fixed_target_tables(model, act_t, act_idx)

    def step(idx: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        idx = idx.to(dev)
        fixed = {name: table[target_index[idx]] for name, table in targets.items()}
        with autocast(tcfg.precision, dev):
            return model.loss(obs_t[obs_idx_t[idx]], act_t[act_idx_t[idx]], **fixed)

    def save_best(best: torch.nn.Module, at_step: int, record: dict[str, Any]) -> None:
        write_step_policy(run, at_step, out / BEST, best, demos, tok_hash, cfg, record)

    evaluation = PeriodicEvaluation(
        run,
        trained,
        env=demos.env,
        train=tcfg,
        sampling=default_sampling(Path(run)),
        device=str(dev),
        save_best=save_best,
    )
    result = train_loop(
        model=model,
        optimizer=optimizer,
        sampler=sampler,
        step_fn=step,
        steps=tcfg.steps,
        lr=tcfg.lr,
        warmup=tcfg.warmup_steps,
        grad_clip=tcfg.grad_clip,
        checkpoint_dir=out / "checkpoints",
        checkpoint_every=tcfg.checkpoint_every,
        keep_checkpoints=tcfg.keep_checkpoints,
        log_path=out / "log.jsonl",
        log_every=tcfg.log_every,
        resume=resume,
        description="policy",
        hook=evaluation,
        average=average,
    )
    model = trained.cpu()
    if tok is not None:
        tok.cpu()
    metrics: dict[str, Any] = {
        "training": _loop_summary(result),
        "final": result.last_metrics,
        "params": sum(p.numel() for p in model.parameters()),
    }
    if (evals := evaluation.summary()) is not None:
        metrics["evals"] = evals
    save_policy(out, model, metrics, demos, tok_hash, cfg)
    policy_hash = read_manifest(out, "policy")["content_hash"]
    if method.needs_tokenizer:
        update_run_manifest(run, policy_hash=policy_hash)
    else:
        update_run_manifest(
            run,
            data=str(cfg.data),
            data_fingerprint=demos.fingerprint,
            method=method.name,
            policy_hash=policy_hash,
        )
    return metrics


def _config_warning(demos: Demonstrations, episodes: np.ndarray, mcfg: Any) -> str | None:
    """The data-dependent warning for a VQ-BeT policy config, if any (baselines have none)."""
    from vqbet_cli.train.advice import shared_start_warning

    if not hasattr(mcfg, "offset_codes"):
        return None
    return shared_start_warning(demos, episodes, mcfg.offset, mcfg.offset_codes)


def weight_average(model: torch.nn.Module, mcfg: Any) -> WeightAverage | None:
    """The moving average of the weights a method's config asks for (`ema_power` > 0)."""
    power = float(getattr(mcfg, "ema_power", 0.0))
    if power <= 0:
        return None
    return WeightAverage(model, power, float(mcfg.ema_max_decay))


def _policy_optimizer(
    model: torch.nn.Module, lr: float, weight_decay: float
) -> torch.optim.Optimizer:
    # Decay matrices only; biases, norms and embeddings are left alone (nanoGPT's split).
    decay = [p for p in model.parameters() if p.requires_grad and p.dim() >= 2]
    no_decay = [p for p in model.parameters() if p.requires_grad and p.dim() < 2]
    return torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": weight_decay},
            {"params": no_decay, "weight_decay": 0.0},
        ],
        lr=lr,
        betas=(0.9, 0.95),
    )


def _policy_spec(model: torch.nn.Module, demos: Demonstrations, cfg: RunConfig) -> dict:
    """A policy artefact's config.yaml; VQ-BeT's carries no method key (absent = vqbet)."""
    method = get_method(cfg.method)
    if method.needs_tokenizer:
        return {
            "policy": to_dict(model.cfg),
            "obs_dim": model.obs_dim,
            "env": demos.env,
            "fps": None,
            "train": to_dict(cfg.train),
        }
    return {
        "method": method.name,
        method.section: to_dict(method.config(cfg)),
        "obs_dim": model.obs_dim,
        "action_dim": model.action_dim,
        "env": demos.env,
        "fps": None,
        "train": to_dict(cfg.train),
    }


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
            **(extra or {}),
        },
    )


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
        model = VQBeT(from_dict(PolicyConfig, spec["policy"]), int(spec["obs_dim"]), tok)
    else:
        mcfg = from_dict(method.config_class(), spec.get(method.section))
        model = method.build(mcfg, int(spec["obs_dim"]), int(spec["action_dim"]), None, None)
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
    obs_dim = int(tensors["obs_normalizer.mean"].shape[0])
    data = locate_data(cfg.data, run)
    env = EpisodeStore.open(data).env if data is not None else None
    info: dict[str, Any] = {"env": env, "checkpoint": step}
    if method.needs_tokenizer:
        tok, tok_manifest = run_tokenizer(run)
        model = VQBeT(cfg.policy, obs_dim, tok)
        info["tokenizer_hash"] = tok_manifest["content_hash"]
    else:
        action_dim = int(tensors["action_normalizer.mean"].shape[0])
        model = method.build(method.config(cfg), obs_dim, action_dim, None, None)
        info["method"] = method.name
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
        run, int(step), folder, model, load_demonstrations(cfg.data), tok_hash, cfg
    )
