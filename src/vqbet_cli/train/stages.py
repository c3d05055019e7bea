"""The two training stages and the artefacts they write.

Stage 1 (`vq`) learns the action tokenizer and writes `tokenizer/`; stage 2 (`gpt`) loads
that tokenizer frozen, checks its hash against the run's record, and writes `policy/`.
The baselines (`RunConfig.method`, see models/methods.py) have no tokenizer: they train
only stage 2, and their `policy/` records the method and its config instead of a
tokenizer hash.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from vqbet_cli.artifacts.files import (
    read_manifest,
)
from vqbet_cli.artifacts.policy import BEST, save_policy, write_step_policy
from vqbet_cli.artifacts.runs import (
    POLICY,
    TOKENIZER,
    observed_demonstrations,
    update_run_manifest,
)
from vqbet_cli.artifacts.tokenizer import finished_tokenizer_metrics, run_tokenizer, save_tokenizer
from vqbet_cli.config import RunConfig, VQBeTConfig
from vqbet_cli.data.demonstrations import (
    BatchSampler,
    Demonstrations,
    load_demonstrations,
    policy_indices,
    policy_split,
    step_windows,
    tokenizer_chunks,
    tokenizer_split,
)
from vqbet_cli.data.goals import GoalSampler, scene_goal_observations, subgoals_reached
from vqbet_cli.device import resolve_device
from vqbet_cli.distributed import (
    LossForward,
    World,
    barrier,
    data_parallel,
    join_world,
    launched_world,
    rank_batch_size,
    rank_seed,
    seed_rank_stream,
)
from vqbet_cli.errors import DataError
from vqbet_cli.models.methods import FitData, Method, build_model, get_method
from vqbet_cli.models.tokenizer import ActionTokenizer
from vqbet_cli.train.average import WeightAverage
from vqbet_cli.train.loop import LoopResult, train_loop
from vqbet_cli.train.precision import autocast, check_precision
from vqbet_cli.train.targets import fixed_target_tables

if TYPE_CHECKING:
    from vqbet_cli.evaluate.goals import CommandedGoal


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
            if launched_world().main:
                record_tokenizer(run, cfg, demos)
            barrier()
            return kept
    train_eps, hold_eps = tokenizer_split(demos, cfg)
    chunks = tokenizer_chunks(demos, train_eps, tcfg.chunk)
    torch.manual_seed(tcfg.seed)
    world, dev = join_world(resolve_device(device))
    tok = ActionTokenizer(tcfg, demos.action_dim)
    tok.normalizer.load_state_dict(_fit_normalizer(demos.actions[_episode_rows(demos, train_eps)]))
    tok.to(dev)
    data = torch.from_numpy(chunks).to(dev)
    sampler = BatchSampler(
        len(chunks), tokenizer_batch_size(tcfg.batch_size, len(chunks), world), tcfg.seed, world
    )
    # The same on every process: the codebooks' re-seeding draws from all processes' rows.
    vq_gen = torch.Generator().manual_seed(tcfg.seed + 1)
    trainer = data_parallel(tok, dev)
    seed_rank_stream(tcfg.seed, world)
    optimizer = torch.optim.AdamW(
        list(tok.encoder.parameters()) + list(tok.decoder.parameters()),
        lr=tcfg.lr,
        weight_decay=tcfg.weight_decay,
    )

    def step(idx: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        loss, info = trainer(data[idx], generator=vq_gen)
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
    metrics: dict[str, Any] = {"training": _loop_summary(result)}
    if world.main:
        tok.cpu()
        tok.eval()
        tok.combo_counts = tok.count_combinations(tok.encode(torch.from_numpy(chunks)))
        metrics["train"] = tokenizer_metrics(tok, chunks)
        if len(hold_eps):
            holdout = tokenizer_chunks(demos, hold_eps, tcfg.chunk)
            metrics["holdout"] = tokenizer_metrics(tok, holdout)
            metrics["holdout_episodes"] = hold_eps.tolist()
        save_tokenizer(out, tok, metrics, demos)
        record_tokenizer(run, cfg, demos)
    barrier()  # the policy stage of every process reads what rank 0 wrote
    return metrics


def tokenizer_batch_size(batch_size: int, chunks: int, world: World) -> int:
    """Each process's tokenizer batch: the config's, or all chunks where there are fewer."""
    if batch_size > chunks:
        return max(1, chunks // world.size)
    return rank_batch_size(batch_size, world, "tokenizer.batch_size")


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


def _episode_rows(demos: Demonstrations, episodes: np.ndarray) -> np.ndarray:
    """Global step indices of the chosen episodes (the normalisers see training data only)."""
    windows = step_windows(demos.episode_ends, episodes)
    return demos.episode_starts[windows[:, 0]] + windows[:, 1]


def _fit_normalizer(values: np.ndarray) -> dict[str, torch.Tensor]:
    from vqbet_cli.models.normalize import Normalizer

    return Normalizer.fit(values).state_dict()


def _loop_summary(result: LoopResult) -> dict[str, Any]:
    summary: dict[str, Any] = {
        "steps": result.steps,
        "seconds": round(result.seconds, 2),
        "samples_per_s": round(result.samples_per_s, 1),
    }
    if result.processes > 1:
        summary["processes"] = result.processes
        summary["rank_digests"] = result.rank_digests
    return summary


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
    demos = observed_demonstrations(cfg)
    if tok is not None and demos.action_dim != tok.action_dim:
        raise DataError(
            f"{cfg.data}: actions have {demos.action_dim} dimensions, the run's "
            f"tokenizer was trained on {tok.action_dim}"
        )
    from vqbet_cli.artifacts.loader import default_sampling
    from vqbet_cli.train.evaluation import PeriodicEvaluation

    if tcfg.eval_every:
        check_periodic_evaluation(cfg, demos.env)  # refused now, not at the first evaluation
    train_eps, hold_eps = policy_split(demos.n_episodes, cfg)
    # Token observations are mostly empty object slots, which say nothing of the start.
    warning = None if cfg.observation.has_tokens else _config_warning(demos, train_eps, mcfg)
    if warning is not None:
        from vqbet_cli.console import err

        err.print(warning, highlight=False)
    windows = step_windows(demos.episode_ends, train_eps)
    chunk = method_chunk(method, mcfg, tok)
    obs_idx, act_idx = policy_indices(demos.episode_ends, windows, mcfg.obs_window, chunk)
    fit = fit_data(demos, train_eps, chunk)
    world, dev = join_world(resolve_device(device))
    check_precision(tcfg.precision, dev)
    torch.manual_seed(tcfg.seed)
    model = build_model(
        method,
        mcfg,
        cfg.observation,
        demos.obs_dim,
        demos.action_dim,
        fit,
        tok,
        cfg.goal.window,
    )
    model.to(dev)
    if tok is not None:
        tok.to(dev)
    act_t = torch.from_numpy(demos.actions).to(dev)
    act_idx_t = torch.from_numpy(act_idx).to(dev)
    # Goals by hindsight from each window's episode, drawn per batch for `future` goals.
    goals = None
    if cfg.goal.conditioned:
        reached = (
            subgoals_reached(demos.env, demos.obs, demos.episode_ends)
            if cfg.goal.source in ("subgoal", "sequence")
            else None
        )
        scene = (
            scene_goal_observations(
                demos.path, demos.env, demos.obs, demos.episode_ends, cfg.goal.window
            )
            if cfg.goal.source == "scene"
            else None
        )
        goals = GoalSampler(
            demos.episode_ends, windows, cfg.goal, rank_seed(tcfg.seed + 2, world), reached, scene
        )
    observations = window_observations(demos, obs_idx, dev, goals)
    sampler = BatchSampler(
        len(windows), rank_batch_size(tcfg.batch_size, world, "train.batch_size"), tcfg.seed, world
    )
    optimizer = policy_optimizer(model, tcfg.lr, tcfg.weight_decay)
    out = Path(run) / POLICY
    # A method that trains with a moving average of its weights (Diffusion Policy) is
    # evaluated and saved as that average.
    average = weight_average(model, mcfg)
    trained = model if average is None else average.model

    # The frozen parts' view of every target (VQ-BeT's codes), once instead of every step.
    targets, target_index = fixed_target_tables(model, act_t, act_idx)
    trainer = data_parallel(LossForward(model), dev)
    seed_rank_stream(tcfg.seed, world)  # dropout: each process its own masks

    def step(idx: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        idx = idx.to(dev)
        fixed = {name: table[target_index[idx]] for name, table in targets.items()}
        with autocast(tcfg.precision, dev):
            return trainer(observations(idx), act_t[act_idx_t[idx]], **fixed)

    def save_best(best: torch.nn.Module, at_step: int, record: dict[str, Any]) -> None:
        write_step_policy(run, at_step, out / BEST, best, demos, tok_hash, cfg, record)

    evaluation = (
        PeriodicEvaluation(
            run,
            trained,
            env=demos.env,
            train=tcfg,
            sampling=default_sampling(Path(run)),
            device=str(dev),
            save_best=save_best,
            goals=periodic_goals(cfg, demos.env, hold_eps),
        )
        if world.main
        else None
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
        generators={"goals": goals.generator} if goals is not None else None,
    )
    if not world.main:  # rank 0 writes the policy
        return {"training": _loop_summary(result), "final": result.last_metrics}
    model = trained.cpu()
    if tok is not None:
        tok.cpu()
    metrics: dict[str, Any] = {
        "training": _loop_summary(result),
        "final": result.last_metrics,
        "params": sum(p.numel() for p in model.parameters()),
    }
    if cfg.goal.conditioned:
        # Where commanded goals come from by default (`vqbet eval --goals random`).
        metrics["holdout_episodes"] = hold_eps.tolist()
    if evaluation is not None and (evals := evaluation.summary()) is not None:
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


def check_periodic_evaluation(cfg: RunConfig, env: str | None) -> None:
    """Refuse evaluations during training (`eval_every`) that cannot run for `cfg` in the
    data's environment `env`: none named, or goals it cannot be commanded."""
    from vqbet_cli.train.evaluation import evaluation_env

    if not cfg.train.eval_every:
        return
    where = evaluation_env(env)
    if cfg.goal.conditioned:
        from vqbet_cli.evaluate.goals import goal_task

        goal_task(where)


def periodic_goals(
    cfg: RunConfig, env: str | None, held_out: np.ndarray
) -> list[CommandedGoal] | None:
    """The goals every evaluation during a goal-conditioned training commands: one per
    evaluation seed, drawn from the run's held-out episodes (all episodes without any)."""
    if not (cfg.train.eval_every and cfg.goal.conditioned):
        return None
    from vqbet_cli.evaluate.goals import draw_goals
    from vqbet_cli.train.evaluation import eval_seeds, evaluation_env

    episodes = held_out.tolist() or None
    seeds = eval_seeds(cfg.train)
    return draw_goals(
        cfg.data, evaluation_env(env), cfg.goal.window, seeds, episodes, cfg.goal.source
    )


def window_observations(
    demos: Demonstrations,
    obs_idx: np.ndarray,
    device: torch.device,
    goals: GoalSampler | None = None,
) -> Any:
    """`observations(rows)`: the observation windows of training rows, (B, h, O) state
    windows ((B, g + h, O) with `goals`, each row's goal first), or, with cameras,
    `FrameWindows` holding each distinct frame of the batch once (frames stay uint8 in
    memory; the encoder converts the ones a batch uses)."""
    obs_t = torch.from_numpy(demos.obs).to(device)
    obs_idx_t = torch.from_numpy(obs_idx).to(device)
    if goals is not None and goals.extra_obs is not None:  # goals that are not data steps
        obs_t = torch.cat([obs_t, torch.from_numpy(goals.extra_obs).to(device)])
    if goals is not None:
        return lambda rows: obs_t[torch.cat([goals(rows).to(device), obs_idx_t[rows]], dim=1)]
    if not demos.frames:
        return lambda rows: obs_t[obs_idx_t[rows]]
    from vqbet_cli.models.observed import FrameWindows

    frames_t = {key: torch.from_numpy(value) for key, value in demos.frames.items()}

    def observations(rows: torch.Tensor) -> FrameWindows:
        steps = obs_idx_t[rows]  # (B, h) global step indices
        distinct, index = torch.unique(steps, return_inverse=True)
        picked = distinct.cpu()
        return FrameWindows(
            frames={key: value[picked].to(device) for key, value in frames_t.items()},
            index=index,
            state=obs_t[steps],
        )

    return observations


def _config_warning(demos: Demonstrations, episodes: np.ndarray, mcfg: Any) -> str | None:
    """The data-dependent warning for VQ-BeT's config (VQBeTConfig), if any (baselines
    have none)."""
    from vqbet_cli.train.advice import shared_start_warning

    if not isinstance(mcfg, VQBeTConfig) or demos.obs_dim == 0:
        return None
    return shared_start_warning(demos, episodes, mcfg.offset, mcfg.offset_codes)


def weight_average(model: torch.nn.Module, mcfg: Any) -> WeightAverage | None:
    """The moving average of the weights a method's config asks for (`ema_power` > 0)."""
    power = float(getattr(mcfg, "ema_power", 0.0))
    if power <= 0:
        return None
    return WeightAverage(model, power, float(mcfg.ema_max_decay))


def policy_optimizer(
    model: torch.nn.Module,
    lr: float,
    weight_decay: float,
    foreach: bool | None = None,
    fused: bool | None = None,
) -> torch.optim.Optimizer:
    """The policy stage's AdamW; `foreach` and `fused` pick torch's implementation (None:
    torch's default), for benchmarks/performance/train_step.py."""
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
        foreach=foreach,
        fused=fused,
    )
