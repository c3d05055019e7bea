"""The policy methods `vqbet train --method` knows, and how each one's model is built.

This registry is the one list of method names: the command line's options and help texts,
`vqbet benchmark` and `vqbet ablate` take theirs from `method_names()`. Every method's
model provides the policy-model interface `Policy` runs (see VQBeT) and a
`loss(obs, chunks)` the shared training loop minimises. A method's config is a section of
the run config (`Method.section`, a class of `vqbet_cli.config`); only VQ-BeT needs the
residual-VQ tokenizer stage. Importing this module loads neither torch nor numpy.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import ModuleType
from typing import TYPE_CHECKING, Any

from vqbet_cli.config import (
    BCConfig,
    BESOConfig,
    BeTConfig,
    DiffusionConfig,
    ObservationConfig,
    RunConfig,
    VQBeTConfig,
)
from vqbet_cli.errors import DataError, NotAvailableError, UnknownNameError

if TYPE_CHECKING:
    import numpy as np
    from torch import nn

BASELINES = "vqbet_cli.models.baselines"
DIFFUSION_MODULE = f"{BASELINES}.diffusion"


@dataclass
class FitData:
    """The training split, for what a model fits before training (normalisers, bins)."""

    obs: np.ndarray  # (N, O) observation rows
    actions: np.ndarray  # (N, A) action rows
    chunks: np.ndarray  # (N, n, A) the action chunk starting at every step


# build(method config, obs_dim, action_dim, fit data or None, tokenizer or None, goal
# window) -> model; without fit data the model is blank, for loading saved weights into.
# A goal window g > 0 makes the model goal-conditioned (WindowChunkModel.goal_window).
Builder = Callable[[Any, int, int, "FitData | None", Any, int], "nn.Module"]


def _installed() -> None:
    """The check of a method whose model always ships with the package."""


@dataclass(frozen=True)
class Method:
    """One entry of the registry."""

    name: str
    section: str  # the run config's section (and the saved policy config's key) for it
    needs_tokenizer: bool
    config_class: type  # the section's class, in vqbet_cli.config
    build: Builder
    # Fields of the section that the method's name sets (the diffusion backbone).
    fixed: Mapping[str, Any] = field(default_factory=dict, hash=False)
    # Raises NotAvailableError where the method's model cannot be built here.
    require: Callable[[], None] = _installed
    # Trains only goal-conditioned (classifier-free guidance needs a goal to drop).
    needs_goal: bool = False

    def from_run(self, cfg: RunConfig) -> Any:
        """The method's config as the run config gives it: its section, with the fields
        the method's name sets."""
        return dataclasses.replace(getattr(cfg, self.section), **self.fixed)

    def config(self, cfg: RunConfig) -> Any:
        """The method's config from a run config, validated."""
        return self.checked(getattr(cfg, self.section))

    def checked(self, section: Any) -> Any:
        """A config of the method's class with the fields its name sets, validated; the
        method is refused where its model cannot be built here."""
        self.require()
        mcfg = dataclasses.replace(section, **self.fixed)
        mcfg.validate()
        return mcfg


def fit_normalizers(model: nn.Module, fit: FitData) -> None:
    """Fit a baseline's observation and action normalisers on the training split."""
    from vqbet_cli.models.normalize import Normalizer

    model.obs_normalizer.load_state_dict(Normalizer.fit(fit.obs).state_dict())
    model.action_normalizer.load_state_dict(Normalizer.fit(fit.actions).state_dict())


def _build_vqbet(
    cfg: VQBeTConfig,
    obs_dim: int,
    action_dim: int,
    fit: FitData | None,
    tokenizer: Any,
    goal_window: int = 0,
) -> nn.Module:
    from vqbet_cli.models.normalize import Normalizer
    from vqbet_cli.models.vqbet import VQBeT

    if tokenizer is None:
        raise ValueError("vqbet is built with its tokenizer")
    model = VQBeT(cfg, obs_dim, tokenizer, goal_window)
    if fit is not None:
        model.obs_normalizer.load_state_dict(Normalizer.fit(fit.obs).state_dict())
    return model


def _fitting_normalizers(module: str, class_name: str) -> Builder:
    """The builder of a baseline whose model is `class_name(cfg, obs_dim, action_dim,
    goal_window)` of `module` and fits only its normalisers (BC, BESO)."""

    def build(
        cfg: Any,
        obs_dim: int,
        action_dim: int,
        fit: FitData | None,
        tokenizer: Any,
        goal_window: int = 0,
    ) -> nn.Module:
        model_class = getattr(importlib.import_module(module), class_name)
        model = model_class(cfg, obs_dim, action_dim, goal_window)
        if fit is not None:
            fit_normalizers(model, fit)
        return model

    return build


def _build_bet(
    cfg: BeTConfig,
    obs_dim: int,
    action_dim: int,
    fit: FitData | None,
    tokenizer: Any,
    goal_window: int = 0,
) -> nn.Module:
    from vqbet_cli.models.baselines.bet import BeTPolicy

    model = BeTPolicy(cfg, obs_dim, action_dim, goal_window)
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
    if not hasattr(module, "DiffusionPolicy"):
        raise NotAvailableError(f"--method {method}: the diffusion policy is not available")
    return module


def _diffusion_method(name: str, backbone: str) -> Method:
    def require() -> None:
        _diffusion(name)

    def build(
        mcfg: DiffusionConfig,
        obs_dim: int,
        action_dim: int,
        fit: FitData | None,
        tokenizer: Any,
        goal_window: int = 0,
    ) -> nn.Module:
        model = _diffusion(name).DiffusionPolicy(mcfg, obs_dim, action_dim, goal_window)
        if fit is not None:
            fit_normalizers(model, fit)
        return model

    # The method's name chooses the backbone; the section sets everything else.
    return Method(name, "diffusion", False, DiffusionConfig, build, {"backbone": backbone}, require)


_BUILD_BESO = _fitting_normalizers(f"{BASELINES}.beso", "BESOPolicy")

METHODS: dict[str, Method] = {
    "vqbet": Method("vqbet", "policy", True, VQBeTConfig, _build_vqbet),
    "bc": Method("bc", "bc", False, BCConfig, _fitting_normalizers(f"{BASELINES}.bc", "BCPolicy")),
    "bet": Method("bet", "bet", False, BeTConfig, _build_bet),
    "diffusion-c": _diffusion_method("diffusion-c", "conv"),
    "diffusion-t": _diffusion_method("diffusion-t", "transformer"),
    # BESO conditioned on the goal (C-BESO), and with classifier-free guidance (CFG-BESO).
    "c-beso": Method("c-beso", "beso", False, BESOConfig, _BUILD_BESO, {"guided": False}),
    "cfg-beso": Method(
        "cfg-beso", "beso", False, BESOConfig, _BUILD_BESO, {"guided": True}, needs_goal=True
    ),
}


def build_model(
    method: Method,
    mcfg: Any,
    observation: ObservationConfig,
    obs_dim: int,
    action_dim: int,
    fit: FitData | None,
    tokenizer: Any,
    goal_window: int = 0,
) -> nn.Module:
    """A method's model for a run's observation: over one state vector of `obs_dim`
    numbers, or, with cameras, behind an `ObservationEncoder` whose state parts hold
    `obs_dim` numbers (`fit.obs` then holds those state rows). `goal_window` g > 0: the
    model reads g goal observations before its window (state observations only)."""
    if observation.has_tokens:
        return _token_model(method, mcfg, observation, obs_dim, action_dim, fit, tokenizer)
    if not observation.has_cameras:
        return method.build(mcfg, obs_dim, action_dim, fit, tokenizer, goal_window)
    if goal_window:
        raise NotAvailableError("goal conditioning over camera observations is not available yet")
    from vqbet_cli.models.normalize import Normalizer
    from vqbet_cli.models.observed import EncodedModel, ObservationEncoder

    encoder = ObservationEncoder(observation, obs_dim)
    if fit is not None:
        encoder.state_normalizer.load_state_dict(Normalizer.fit(fit.obs).state_dict())
    return EncodedModel(
        encoder, _behind(method, mcfg, encoder.output_dim, action_dim, fit, tokenizer)
    )


def _behind(
    method: Method, mcfg: Any, features: int, action_dim: int, fit: FitData | None, tok: Any
) -> nn.Module:
    """The method's model over an encoder's `features` numbers: fitted on the data's actions
    (the encoder has been fitted on its observations), its observation normaliser the
    identity."""
    import numpy as np

    from vqbet_cli.models.observed import identity_normalizer

    inner_fit = None
    if fit is not None:
        zeros = np.zeros((1, features), dtype=np.float32)
        inner_fit = FitData(obs=zeros, actions=fit.actions, chunks=fit.chunks)
    model = method.build(mcfg, features, action_dim, inner_fit, tok)
    identity_normalizer(model)
    return model


def _token_model(
    method: Method,
    mcfg: Any,
    observation: ObservationConfig,
    obs_dim: int,
    action_dim: int,
    fit: FitData | None,
    tokenizer: Any,
) -> nn.Module:
    """A method's model behind a `TokenEncoder` over `observation.tokens`' layout, whose
    width the data's `obs_dim` must be."""
    from vqbet_cli.models.tokens import TokenEncoder, TokenModel, token_layout

    layout = token_layout(observation.tokens)
    if obs_dim != layout.width:
        raise DataError(
            f"the {observation.tokens.layout} token layout takes observations of"
            f" {layout.width} numbers; the data's have {obs_dim}"
        )
    encoder = TokenEncoder(observation.tokens, layout)
    if fit is not None:
        encoder.fit(fit.obs)
    return TokenModel(
        encoder, _behind(method, mcfg, encoder.output_dim, action_dim, fit, tokenizer)
    )


def method_names() -> list[str]:
    """Every method's name, in the registry's order: the one list of them."""
    return list(METHODS)


def get_method(name: str) -> Method:
    """The registry's entry for `name`; an unknown name is a usage error listing the known."""
    if name not in METHODS:
        raise UnknownNameError("method", str(name), method_names())
    return METHODS[name]
