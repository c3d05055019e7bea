"""The policy methods `vqbet train --method` knows, and how each one's model is built.

Every method's model provides the policy-model interface `Policy` runs (see VQBeT) and a
`loss(obs, chunks)` the shared training loop minimises. A method's config is a section of
the run config (`Method.section`); only VQ-BeT needs the residual-VQ tokenizer stage.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from torch import nn

from vqbet_cli.config import BCConfig, BeTConfig, RunConfig, VQBeTConfig, from_dict
from vqbet_cli.errors import NotAvailableError, UnknownNameError

DIFFUSION_MODULE = "vqbet_cli.models.baselines.diffusion"


@dataclass
class FitData:
    """The training split, for what a model fits before training (normalisers, bins)."""

    obs: np.ndarray  # (N, O) observation rows
    actions: np.ndarray  # (N, A) action rows
    chunks: np.ndarray  # (N, n, A) the action chunk starting at every step


# build(method config, obs_dim, action_dim, fit data or None, tokenizer or None) -> model;
# without fit data the model is blank, for loading saved weights into.
Builder = Callable[[Any, int, int, FitData | None, Any], nn.Module]


@dataclass(frozen=True)
class Method:
    """One entry of the registry."""

    name: str
    section: str  # the run config's section (and the saved policy config's key) for it
    needs_tokenizer: bool
    config_class: Callable[[], type]  # called lazily: a method's module may be absent
    from_run: Callable[[RunConfig], Any]  # its config, as the run config gives it
    build: Builder

    def config(self, cfg: RunConfig) -> Any:
        """The method's config from a run config, validated."""
        mcfg = self.from_run(cfg)
        if hasattr(mcfg, "validate"):
            mcfg.validate()
        return mcfg


def fit_normalizers(model: nn.Module, fit: FitData) -> None:
    """Fit a baseline's observation and action normalisers on the training split."""
    from vqbet_cli.models.normalize import Normalizer

    model.obs_normalizer.load_state_dict(Normalizer.fit(fit.obs).state_dict())
    model.action_normalizer.load_state_dict(Normalizer.fit(fit.actions).state_dict())


def _build_vqbet(
    cfg: VQBeTConfig, obs_dim: int, action_dim: int, fit: FitData | None, tokenizer: Any
) -> nn.Module:
    from vqbet_cli.models.normalize import Normalizer
    from vqbet_cli.models.vqbet import VQBeT

    if tokenizer is None:
        raise ValueError("vqbet is built with its tokenizer")
    model = VQBeT(cfg, obs_dim, tokenizer)
    if fit is not None:
        model.obs_normalizer.load_state_dict(Normalizer.fit(fit.obs).state_dict())
    return model


def _build_bc(
    cfg: BCConfig, obs_dim: int, action_dim: int, fit: FitData | None, tokenizer: Any
) -> nn.Module:
    from vqbet_cli.models.baselines.bc import BCPolicy

    model = BCPolicy(cfg, obs_dim, action_dim)
    if fit is not None:
        fit_normalizers(model, fit)
    return model


def _build_bet(
    cfg: BeTConfig, obs_dim: int, action_dim: int, fit: FitData | None, tokenizer: Any
) -> nn.Module:
    from vqbet_cli.models.baselines.bet import BeTPolicy

    model = BeTPolicy(cfg, obs_dim, action_dim)
    if fit is not None:
        fit_normalizers(model, fit)
        model.fit_bins(fit.chunks)
    return model


def _diffusion(method: str) -> ModuleType:
    """The diffusion policy's module, or a clear refusal where it is not installed."""
    try:
        module = importlib.import_module(DIFFUSION_MODULE)
    except ImportError as exc:
        raise NotAvailableError(
            f"--method {method}: the diffusion policy is not available ({exc})"
        ) from None
    if not all(hasattr(module, name) for name in ("DiffusionConfig", "DiffusionPolicy")):
        raise NotAvailableError(f"--method {method}: the diffusion policy is not available")
    return module


def _diffusion_method(name: str, backbone: str) -> Method:
    def config_class() -> type:
        return _diffusion(name).DiffusionConfig

    def from_run(cfg: RunConfig) -> Any:
        # The method's name chooses the backbone; the section sets everything else.
        return from_dict(config_class(), {**cfg.diffusion, "backbone": backbone})

    def build(
        mcfg: Any, obs_dim: int, action_dim: int, fit: FitData | None, tokenizer: Any
    ) -> nn.Module:
        model = _diffusion(name).DiffusionPolicy(mcfg, obs_dim, action_dim)
        if fit is not None:
            fit_normalizers(model, fit)
        return model

    return Method(name, "diffusion", False, config_class, from_run, build)


METHODS: dict[str, Method] = {
    "vqbet": Method(
        "vqbet", "policy", True, lambda: VQBeTConfig, lambda cfg: cfg.policy, _build_vqbet
    ),
    "bc": Method("bc", "bc", False, lambda: BCConfig, lambda cfg: cfg.bc, _build_bc),
    "bet": Method("bet", "bet", False, lambda: BeTConfig, lambda cfg: cfg.bet, _build_bet),
    "diffusion-c": _diffusion_method("diffusion-c", "conv"),
    "diffusion-t": _diffusion_method("diffusion-t", "transformer"),
}


def get_method(name: str) -> Method:
    """The registry's entry for `name`; an unknown name is a usage error listing the known."""
    if name not in METHODS:
        raise UnknownNameError("method", str(name), list(METHODS))
    return METHODS[name]
