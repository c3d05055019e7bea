"""Adopting runs trained elsewhere as arms of a study.

A study's arms need not all train in one process: an arm trained with `vqbet train` on
another machine, or in an earlier sitting, can stand in for the arm the study would train,
provided it was trained exactly as that arm would be. "Exactly" is judged on what training
reads: the method, its config section (and the tokenizer's, for VQ-BeT), the optimisation
settings, the data fraction, and the data itself by its fingerprint.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from vqbet_cli.ablate.variants import seeded_config
from vqbet_cli.artifacts.files import read_manifest
from vqbet_cli.config import RunConfig, to_dict
from vqbet_cli.errors import UsageError

if TYPE_CHECKING:
    from vqbet_cli.ablate.study import Study

# Settings that change what is written to disk or logged, never the trained weights.
_BOOKKEEPING = ("checkpoint_every", "keep_checkpoints", "log_every")


def training_view(cfg: RunConfig) -> dict[str, Any]:
    """The part of a run config that determines its trained policy, data path aside."""
    from vqbet_cli.models.methods import get_method

    method = get_method(cfg.method)
    train = {k: v for k, v in to_dict(cfg.train).items() if k not in _BOOKKEEPING}
    if train["eval_every"] == 0:  # no periodic evaluation: its episodes and seeds are unused
        train.pop("eval_episodes")
        train.pop("eval_seed")
    view = {
        "method": cfg.method,
        "data_fraction": cfg.data_fraction,
        "train": train,
        # Through the method's own config class: defaults written out or left implicit
        # compare equal (a section may be a plain mapping, as the diffusion one is).
        method.section: to_dict(method.from_run(cfg)),
    }
    if method.needs_tokenizer:
        view["tokenizer"] = to_dict(cfg.tokenizer)
    return view


def _differences(want: Any, got: Any, path: str = "") -> list[str]:
    if isinstance(want, dict) and isinstance(got, dict):
        found = []
        for key in sorted(set(want) | set(got)):
            found += _differences(want.get(key), got.get(key), f"{path}.{key}" if path else key)
        return found
    return [] if want == got else [f"{path} ({got!r}, the arm's {want!r})"]


def _data_fingerprint(run: Path) -> str | None:
    return read_manifest(run, "run", verify=False).get("data_fingerprint")


def match_adopted(
    base: Path, arms: list[tuple[str, RunConfig]], runs: list[Path]
) -> dict[str, Path]:
    """Which arm each run in `runs` stands in for: {arm key: run}.

    `arms` lists each trainable arm's key and the config the study would train it with.
    A run must hold a trained policy, match one arm's training view exactly and share the
    base's data fingerprint; otherwise UsageError says how it differs from the nearest arm.
    """
    from vqbet_cli.artifacts.runs import load_run_config

    data = _data_fingerprint(base)
    views = [(key, cfg.method, training_view(cfg)) for key, cfg in arms]  # once, not per run
    adopted: dict[str, Path] = {}
    for run in runs:
        run = Path(run)
        if not (run / "policy" / "manifest.json").exists():
            raise UsageError(f"{run}: no trained policy to adopt")
        cfg = load_run_config(run)
        if _data_fingerprint(run) != data:
            raise UsageError(f"{run}: trained on other data than {base}")
        view = training_view(cfg)
        found = [key for key, _, arm_view in views if arm_view == view]
        if not found:
            nearest = [(key, v) for key, method, v in views if method == cfg.method]
            if not nearest:
                methods = ", ".join(sorted({method for _, method, _ in views}))
                raise UsageError(f"{run}: a {cfg.method} run; this study trains {methods}")
            key, arm_view = min(nearest, key=lambda a: len(_differences(a[1], view)))
            diff = "; ".join(_differences(arm_view, view)[:3])
            raise UsageError(f"{run}: trained unlike any arm; nearest is {key}: {diff}")
        if found[0] in adopted:
            raise UsageError(f"{run} and {adopted[found[0]]} both stand in for {found[0]}")
        adopted[found[0]] = run
    return adopted


def adopt_runs(study: Study, runs: list[Path]) -> dict[str, Path]:
    """`match_adopted` over every arm of `study` that trains, keyed by arm folder name."""
    if not runs:
        return {}
    arms = [
        (study.arm_dir(v, s).name, seeded_config(v.change(study.base_cfg), s, study.steps))
        for v, s in study.arms()
        if v.trains
    ]
    return match_adopted(study.base, arms, runs)
