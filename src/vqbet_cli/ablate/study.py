"""Run an ablation: train every (variant, seed) arm with the same budget, evaluate each on
the same episodes, and keep each arm's result so an interrupted study resumes.

Layout of `<base>/ablations/<id>/`:

    plan.json                  what is compared (variants, seeds, budget, episodes)
    arms/<variant>-s<seed>/    a run directory per trained arm, and its result.json
    tokenizers.json            which arm's tokenizer each shared tokenizer key is
    results.json, table.md, bars.png   written once every arm has a result
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vqbet_cli.ablate.variants import BASE, Variant, seeded_config, tokenizer_key
from vqbet_cli.artifacts.files import atomic_write_text, read_manifest
from vqbet_cli.config import RunConfig, to_dict
from vqbet_cli.errors import UsageError

PLAN, RESULT, TOKENIZERS = "plan.json", "result.json", "tokenizers.json"


@dataclass
class Study:
    base: Path
    base_cfg: RunConfig
    folder: Path
    variants: list[Variant]
    seeds: list[int]
    steps: int
    episodes: int
    eval_seed: int
    device: str = "cpu"
    # Runs trained elsewhere that stand in for arms, by arm folder name (ablate/adopt.py).
    adopted: dict[str, Path] = field(default_factory=dict)

    def plan(self) -> dict[str, Any]:
        return {
            "base": str(self.base),
            "base_config": to_dict(self.base_cfg),
            "variants": [{"name": v.name, "label": v.label} for v in self.variants],
            "seeds": self.seeds,
            "steps": self.steps,
            "episodes": self.episodes,
            "eval_seed": self.eval_seed,
        }

    def arm_dir(self, variant: Variant, seed: int) -> Path:
        return self.folder / "arms" / f"{variant.name}-s{seed}"

    def arms(self) -> list[tuple[Variant, int]]:
        # Seed-major, base first: an arm that only samples differently finds its base trained.
        return [(v, s) for s in self.seeds for v in self.variants]

    def base_is_reusable(self, seed: int) -> bool:
        """Whether the base run itself is the base arm for `seed` (same seed and budget)."""
        cfg = self.base_cfg
        return (
            cfg.train.seed == seed
            and cfg.tokenizer.seed == seed
            and cfg.train.steps == self.steps
            and cfg.data_fraction == 1.0
            and (self.base / "policy" / "manifest.json").exists()
        )


def study_id(variants: list[Variant], seeds: int, steps: int, episodes: int) -> str:
    names = "+".join(v.name for v in variants if v.name != BASE)
    return f"{names}_s{seeds}_n{steps}_e{episodes}"


def prepare(study: Study, force: bool) -> None:
    """Create the study's folder, or check that an existing one plans the same study (it
    then resumes); with `force` an existing folder is replaced."""
    path = study.folder / PLAN
    plan = study.plan()
    if path.exists():
        if not force and json.loads(path.read_text()) == json.loads(json.dumps(plan)):
            return
        if not force:
            raise UsageError(
                f"{study.folder} holds another study; pass --force to replace it or --name "
                "to keep both"
            )
        shutil.rmtree(study.folder)
    study.folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(plan, indent=2) + "\n")


Announce = Callable[[int, int, Variant, int, str], None]


def parse_only(study: Study, names: str | None) -> set[str] | None:
    """The variant names of a comma-separated `--only`, each checked against the study's."""
    if names is None:
        return None
    chosen = {n.strip() for n in names.split(",") if n.strip()}
    known = [v.name for v in study.variants]
    unknown = sorted(chosen - set(known))
    if unknown or not chosen:
        raise UsageError(
            f"--only: unknown arm {', '.join(unknown) or '(none named)'}; this study has "
            f"{', '.join(known)}"
        )
    return chosen


def partial_note(study: Study, results: list[dict[str, Any]]) -> str | None:
    """What to tell the user when some arms still have no result (None when all do)."""
    total = len(study.arms())
    if len(results) == total:
        return None
    return (
        f"{len(results)} of {total} arms have results; the table is written once the other "
        "arms have theirs"
    )


# Runs a wave of arms (indices into `study.arms()`, independent of each other) elsewhere,
# each arm's result kept in its folder (ablate/ray_launcher.py).
Launcher = Callable[["Study", list[int]], None]


def run_study(
    study: Study,
    announce: Announce | None = None,
    only: set[str] | None = None,
    launcher: Launcher | None = None,
) -> list[dict[str, Any]]:
    """Every arm's result, training and evaluating the arms that have none yet.

    `only`: train and evaluate only the arms of these variants (and the base's, where a
    variant that only samples differently needs it); the others are returned only if they
    already have a result. Splits a study across machines or sittings: copy the `arms/`
    folders together and run it once more. `launcher`: run the arms elsewhere (a Ray
    cluster) in waves of independent arms (`arm_waves`), instead of one after another."""
    if only is not None and any(v.name in only and not v.trains for v in study.variants):
        only = only | {BASE}
    arms = study.arms()
    pending = [
        index
        for index, (variant, seed) in enumerate(arms)
        if not (study.arm_dir(variant, seed) / RESULT).exists()
        and (only is None or variant.name in only)
    ]
    fresh: dict[int, dict[str, Any]] = {}
    if launcher is None:
        for index in pending:
            fresh[index] = run_arm(study, index, announce)
    else:
        for wave in arm_waves(study, pending):
            launcher(study, wave)
    results = []
    for index, (variant, seed) in enumerate(arms):
        result_path = study.arm_dir(variant, seed) / RESULT
        if index in fresh:
            results.append(fresh[index])
        elif result_path.exists():
            results.append(_stored_result(study, variant, seed, result_path))
    return results


def run_arm(study: Study, index: int, announce: Announce | None = None) -> dict[str, Any]:
    """Train (where needed) and evaluate arm `index` of `study.arms()`, and keep its result
    in its folder."""
    arms = study.arms()
    variant, seed = arms[index]
    source, trained = _trained_arm(study, variant, seed, announce, index, len(arms))
    if announce:
        announce(index + 1, len(arms), variant, seed, "evaluating")
    result = _evaluate_arm(study, variant, seed, source)
    result["trained_here"] = trained
    if source == study.adopted.get(study.arm_dir(variant, seed).name):
        result["adopted"] = True
    result_path = study.arm_dir(variant, seed) / RESULT
    result_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(result_path, json.dumps(result, indent=2) + "\n")
    return result


def arm_waves(study: Study, pending: list[int]) -> list[list[int]]:
    """The pending arms in groups that may run at the same time, each group after the
    one before: first the arms that train a tokenizer no other arm has trained yet (one
    per tokenizer) and the arms without one, then the arms that reuse those tokenizers,
    then the arms that only sample differently (they evaluate their base arm's policy).
    Every arm then trains exactly what it would one after another."""
    from vqbet_cli.models.methods import get_method

    arms = study.arms()
    first, reusing, sampling = [], [], []
    keys_trained: set[str] = set()
    for index in pending:
        variant, seed = arms[index]
        if not variant.trains:
            sampling.append(index)
            continue
        cfg = seeded_config(variant.change(study.base_cfg), seed, study.steps)
        if not get_method(cfg.method).needs_tokenizer or _shared_tokenizer(study, cfg):
            first.append(index)
            continue
        key = tokenizer_key(cfg)
        (reusing if key in keys_trained else first).append(index)
        keys_trained.add(key)
    return [wave for wave in (first, reusing, sampling) if wave]


def _stored_result(study: Study, variant: Variant, seed: int, path: Path) -> dict[str, Any]:
    """An arm's saved result, checked against the study: arm folders are copied between
    machines and sittings, and one from another study must not enter the table unseen."""
    try:
        result = json.loads(path.read_text())
        summary = result["summary"]
        found = _evaluated_as(
            result["variant"],
            result["seed"],
            summary["episodes"],
            summary["seed0"],
            result.get("training", {}).get("steps", study.steps),
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(
            f"{path}: not an arm's result ({exc}); delete it to evaluate the arm again"
        ) from exc
    wanted = _evaluated_as(variant.name, seed, study.episodes, study.eval_seed, study.steps)
    if found != wanted:
        raise UsageError(
            f"{path}: the result of another study ({found}; this study: {wanted}); delete it "
            "to evaluate the arm again"
        )
    return result


def _evaluated_as(name: str, seed: int, episodes: int, seed0: int, steps: int) -> str:
    plural = "" if episodes == 1 else "s"
    return f"{name}, seed {seed}, {steps} steps, {episodes} episode{plural} from seed {seed0}"


def _trained_arm(
    study: Study,
    variant: Variant,
    seed: int,
    announce: Announce | None,
    index: int,
    total: int,
) -> tuple[Path, bool]:
    """The run directory holding the arm's trained policy, training it where needed."""
    from vqbet_cli.artifacts.runs import save_run_config
    from vqbet_cli.models.methods import get_method
    from vqbet_cli.train.stages import train_policy, train_tokenizer

    if not variant.trains:
        base_arm = study.arm_dir(study.variants[0], seed)
        return Path(json.loads((base_arm / RESULT).read_text())["source"]), False
    if variant.name == BASE and study.base_is_reusable(seed):
        return study.base, False
    if (adopted := study.adopted.get(study.arm_dir(variant, seed).name)) is not None:
        return adopted, False
    run = study.arm_dir(variant, seed)
    cfg = seeded_config(variant.change(study.base_cfg), seed, study.steps)
    cfg.validate()
    if announce:
        announce(index + 1, total, variant, seed, "training")
    save_run_config(run, cfg)
    needs_tokenizer = get_method(cfg.method).needs_tokenizer
    if needs_tokenizer and not (run / "tokenizer" / "manifest.json").exists():
        shared = _shared_tokenizer(study, cfg)
        if shared is not None:
            _copy_tokenizer(shared, run)
        else:
            train_tokenizer(run, cfg, study.device)
            _remember_tokenizer(study, cfg, run)
    resume = any((run / "policy" / "checkpoints").glob("*"))  # an interrupted arm continues
    train_policy(run, cfg, study.device, resume=resume)
    return run, True


def _tokenizer_index(study: Study) -> dict[str, str]:
    path = study.folder / TOKENIZERS
    index = json.loads(path.read_text()) if path.exists() else {}
    for seed in study.seeds:  # the base run's tokenizer serves arms that match it
        if study.base_is_reusable(seed):
            key = tokenizer_key(seeded_config(study.base_cfg, seed, study.steps))
            index.setdefault(key, str(study.base))
    return index


def _shared_tokenizer(study: Study, cfg: RunConfig) -> Path | None:
    found = _tokenizer_index(study).get(tokenizer_key(cfg))
    if found and (Path(found) / "tokenizer" / "manifest.json").exists():
        return Path(found)
    return None


def _remember_tokenizer(study: Study, cfg: RunConfig, run: Path) -> None:
    path = study.folder / TOKENIZERS
    index = json.loads(path.read_text()) if path.exists() else {}
    index[tokenizer_key(cfg)] = str(run)
    atomic_write_text(path, json.dumps(index, indent=2) + "\n")


def _copy_tokenizer(source_run: Path, run: Path) -> None:
    """Give `run` the tokenizer `source_run` trained, recorded as the run's own."""
    from vqbet_cli.artifacts.runs import update_run_manifest

    target = run / "tokenizer"
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(source_run / "tokenizer", target, ignore=shutil.ignore_patterns("checkpoints"))
    source = read_manifest(source_run, "run", verify=False)
    tok = read_manifest(target, "tokenizer")
    update_run_manifest(
        run,
        data=source.get("data"),
        data_fingerprint=source.get("data_fingerprint"),
        tokenizer_hash=tok["content_hash"],
        policy_hash=None,
    )


def _evaluate_arm(study: Study, variant: Variant, seed: int, source: Path) -> dict[str, Any]:
    from vqbet_cli.artifacts.loader import default_sampling, load_policy
    from vqbet_cli.artifacts.runs import load_run_config, locate_data
    from vqbet_cli.data.store import EpisodeStore
    from vqbet_cli.envs.registry import get_spec
    from vqbet_cli.evaluate.run import EvalOptions, evaluate_policy
    from vqbet_cli.models.policy import SamplingConfig
    from vqbet_cli.stats import metric_mean
    from vqbet_cli.train.evaluation import evaluation_env

    cfg = load_run_config(source)
    env = evaluation_env(EpisodeStore.open(locate_data(cfg.data, source) or cfg.data).env)
    # Every arm samples as the base recommends (its sampling.yaml), plus the variant's change.
    # An arm of another method keeps only the seed: the rest is tuned to the base's method
    # (a diffusion arm executes its chunks its own way, see `default_execution`).
    sampling = default_sampling(study.base)
    if cfg.method != study.base_cfg.method:
        sampling = SamplingConfig(seed=sampling.seed)
    sampling = dataclasses.replace(
        sampling, **{k: v for k, v in variant.sampling.items() if v is not None}
    )
    # float64: every arm is evaluated alike, whenever it ran (studies begun before float32
    # became the default evaluated in float64), and its episodes do not depend on the batch.
    policy = load_policy(source, device=study.device, sampling=sampling, dtype="float64")
    options = EvalOptions(study.episodes, study.eval_seed)
    names = get_spec(env).headline
    if policy.goal_window:
        # Goal-conditioned arms: every arm commanded the same goals, drawn from the base
        # run's held-out episodes, and ranked by the goal score first.
        from vqbet_cli.evaluate.goals import goal_metric, held_out_goals

        seeds = list(range(study.eval_seed, study.eval_seed + study.episodes))
        goals, where = held_out_goals(
            study.base, env, policy.goal_window, seeds, source=policy.goal_source
        )
        options = dataclasses.replace(options, goals=tuple(goals), goals_from=where)
        metric = goal_metric(env)
        names = (metric, *[name for name in names if name != metric])
    summary = evaluate_policy(policy, env, options).summary
    headline = {m: metric_mean(summary.get(m)) for m in names}
    training = {}
    metrics_path = source / "policy" / "metrics.json"
    if metrics_path.exists():
        training = json.loads(metrics_path.read_text()).get("training", {})
    return {
        "variant": variant.name,
        "label": variant.label,
        "seed": seed,
        "source": str(source),
        "env": env,
        "metrics": headline,
        "summary": summary,
        "training": training,
    }
