"""The variants an ablation compares: each one change to the base run's configuration."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from vqbet_cli.config import RunConfig, to_dict
from vqbet_cli.errors import UsageError

BASE = "base"


@dataclass(frozen=True)
class Variant:
    """One arm of an ablation: a name, what it changes, and how."""

    name: str  # a folder-safe name: base, no-residual, beta-1, ...
    label: str  # what a reader sees in the table: "beta = 1"
    change: Callable[[RunConfig], RunConfig] = field(compare=False)
    # Sampling options at evaluation (dead-code masking changes sampling, not training).
    sampling: dict[str, Any] = field(default_factory=dict, compare=False)
    # A variant that only samples differently evaluates the base's trained policies.
    trains: bool = True


def _replace(cfg: RunConfig, section: str, **values: Any) -> RunConfig:
    return dataclasses.replace(
        cfg, **{section: dataclasses.replace(getattr(cfg, section), **values)}
    )


def _number(value: float) -> str:
    return f"{value:g}"


def base_variant() -> Variant:
    return Variant(BASE, "base", lambda cfg: cfg)


def variants_from_options(
    base: RunConfig,
    *,
    no_residual: bool = False,
    beta: float | None = None,
    no_offset: bool = False,
    chunk: int | None = None,
    autoregressive: bool = False,
    codebook_size: int | None = None,
    mask_dead_codes: bool = False,
    data_fraction: float | None = None,
) -> list[Variant]:
    """The base variant, then one per option given, in the paper's order. Options that would
    leave the base unchanged, or that the base's method does not have, are refused."""
    if base.method != "vqbet":
        raise UsageError(
            f"ablations vary VQ-BeT's options; the base run was trained with {base.method}"
        )
    tok, pol = base.tokenizer, base.policy
    chosen: list[Variant] = []
    if no_residual:
        if tok.layers == 1:
            raise UsageError("--no-residual: the base already has a single VQ layer")
        chosen.append(
            Variant(
                "no-residual",
                "single-layer VQ",
                lambda cfg: _replace(cfg, "tokenizer", layers=1),
            )
        )
    if beta is not None:
        if not (math.isfinite(beta) and beta >= 0):
            raise UsageError("--beta must be a finite number >= 0")
        if beta == pol.beta:
            raise UsageError(f"--beta {_number(beta)}: the base already has beta {_number(beta)}")
        chosen.append(
            Variant(
                f"beta-{_number(beta)}",
                f"beta = {_number(beta)}",
                lambda cfg: _replace(cfg, "policy", beta=beta),
            )
        )
    if no_offset:
        if not pol.offset:
            raise UsageError("--no-offset: the base has no offset head already")
        chosen.append(
            Variant(
                "no-offset", "no offset head", lambda cfg: _replace(cfg, "policy", offset=False)
            )
        )
    if chunk is not None:
        if chunk < 1:
            raise UsageError("--chunk must be >= 1")
        if chunk == tok.chunk:
            raise UsageError(f"--chunk {chunk}: the base already predicts chunks of {chunk}")
        chosen.append(
            Variant(
                f"chunk-{chunk}",
                f"action chunk {chunk}",
                lambda cfg: _replace(cfg, "tokenizer", chunk=chunk),
            )
        )
    if autoregressive:
        if pol.autoregressive:
            raise UsageError("--autoregressive: the base already predicts codes autoregressively")
        chosen.append(
            Variant(
                "autoregressive",
                "autoregressive codes",
                lambda cfg: _replace(cfg, "policy", autoregressive=True),
            )
        )
    if codebook_size is not None:
        if codebook_size < 2:
            raise UsageError("--codebook-size must be >= 2")
        if codebook_size == tok.codebook_size:
            raise UsageError(f"--codebook-size {codebook_size}: the base already has that size")
        chosen.append(
            Variant(
                f"codebook-{codebook_size}",
                f"{codebook_size} codes per layer",
                lambda cfg: _replace(cfg, "tokenizer", codebook_size=codebook_size),
            )
        )
    if mask_dead_codes:
        chosen.append(
            Variant(
                "mask-dead-codes",
                "dead codes masked",
                lambda cfg: cfg,
                sampling={"mask_dead_codes": True},
                trains=False,
            )
        )
    if data_fraction is not None:
        if not 0.0 < data_fraction < 1.0:
            raise UsageError("--data-fraction must be between 0 and 1 (exclusive)")
        chosen.append(
            Variant(
                f"data-{_number(data_fraction)}",
                f"{_number(100 * data_fraction)}% of the data",
                lambda cfg: dataclasses.replace(cfg, data_fraction=data_fraction),
            )
        )
    if not chosen:
        raise UsageError(
            "name at least one variant (--no-residual, --beta B, --no-offset, --chunk N, "
            "--autoregressive, --codebook-size K, --mask-dead-codes, --data-fraction F)"
        )
    return [base_variant(), *chosen]


def seeded_config(cfg: RunConfig, seed: int, steps: int) -> RunConfig:
    """`cfg` with both stages seeded by `seed`, the policy trained `steps` steps, and no
    periodic evaluation (every arm is judged by the same final evaluation)."""
    cfg = _replace(cfg, "tokenizer", seed=seed)
    return _replace(cfg, "train", seed=seed, steps=steps, eval_every=0)


def tokenizer_key(cfg: RunConfig) -> str:
    """Arms whose tokenizer would be trained identically share one: this names it."""
    spec = {"tokenizer": to_dict(cfg.tokenizer), "data": cfg.data, "fraction": cfg.data_fraction}
    if cfg.data_fraction < 1.0:
        spec["pool_seed"] = cfg.train.seed  # the episode pool follows the training seed
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


# `--methods all`: every method of the registry besides the base's.
ALL_METHODS = "all"


def parse_methods(text: str, conditioned: bool = True) -> list[str]:
    """The methods a comma-separated `--methods` names, in its order (`all`: every method
    the registry knows, those that train goal-conditioned only where the base run is
    `conditioned`); each name is checked against the registry."""
    from vqbet_cli.models.methods import get_method, method_names

    names = [name.strip() for name in text.split(",") if name.strip()]
    if names == [ALL_METHODS]:
        return [name for name in method_names() if conditioned or not get_method(name).needs_goal]
    for name in names:
        get_method(name)  # unknown names are refused, listing the known ones
    if len(set(names)) < len(names):
        raise UsageError(f"--methods names a method twice: {text}")
    return names


def method_variants(base: RunConfig, methods: list[str]) -> list[Variant]:
    """The base run's method first, then each other method trained on the same data with
    the same budget (each reads its own config section of the base's config)."""
    from vqbet_cli.models.methods import get_method

    chosen = [base_variant()]
    for name in methods:
        get_method(name)  # unknown names are refused, listing the known ones
        if name == base.method:
            continue
        chosen.append(Variant(name, name, lambda cfg, m=name: dataclasses.replace(cfg, method=m)))
    if len(chosen) == 1:
        raise UsageError("name at least one method besides the base's")
    return chosen
