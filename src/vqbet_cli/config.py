"""One dataclass per stage, validated, saved beside its artefact as YAML.

Defaults are the paper's PushT settings where the paper gives them; fields whose value
differs from the paper say so and why.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from vqbet_cli.errors import UsageError
from vqbet_cli.models.vision.config import EncoderConfig

T = TypeVar("T")

OFFSET_CODES = ("sampled", "true")
PRECISIONS = ("fp32", "bf16")  # of policy training
DIFFUSION_BACKBONES = ("conv", "transformer")
# Where a training window's goal comes from, by hindsight (see GoalConfig).
GOAL_SOURCES = ("final", "future", "subgoal", "sequence", "scene")
DIFFUSION_SCHEDULERS = ("ddim", "ddpm")
BETA_SCHEDULES = ("squaredcos", "linear")  # of the diffusion noise


@dataclass
class TokenizerConfig:
    """Residual-VQ action tokenizer (stage 1)."""

    chunk: int = 5  # action chunk length n
    layers: int = 2  # residual VQ layers N_q
    codebook_size: int = 16  # codes per layer K
    latent_dim: int = 512
    # 256 rather than the authors' 128: measured lower held-out reconstruction error on PushT.
    hidden_dim: int = 256
    ema_decay: float = 0.8
    commitment_weight: float = 1.0
    kmeans_init: bool = True
    # A code whose EMA usage falls below this many assignments per batch is re-seeded.
    dead_code_threshold: float = 1e-3
    steps: int = 6000
    batch_size: int = 1024
    lr: float = 3e-3
    weight_decay: float = 1e-4
    holdout_fraction: float = 0.1  # share of episodes kept out for the held-out metrics
    seed: int = 0

    def validate(self) -> None:
        _positive(
            self,
            "chunk",
            "layers",
            "codebook_size",
            "latent_dim",
            "hidden_dim",
            "steps",
            "batch_size",
        )
        if not 0.0 < self.ema_decay < 1.0:
            raise UsageError("ema_decay must be in (0, 1)")
        _rate(self, "lr")
        _non_negative(self, "weight_decay", "commitment_weight", "dead_code_threshold", "seed")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise UsageError("holdout_fraction must be in [0, 1)")


@dataclass
class VQBeTConfig:
    """GPT policy over an observation window, with code and offset heads (stage 2)."""

    obs_window: int = 5  # h
    n_layer: int = 6
    n_head: int = 6
    n_embd: int = 120
    dropout: float = 0.1
    beta: float = 0.1  # weight of the secondary codes' focal loss
    primary_weight: float = 1.0
    # Offsets are learnt in normalised action units (std 1, ~100 px on PushT), where an L1 of
    # 0.01 is a pixel; 10 brings them to the scale of the code losses.
    offset_weight: float = 10.0
    # Which codes the offset is learnt for: "sampled" from the predicted code distributions (the
    # paper's L_offset, so the offset learns to repair the codes the policy will pick), or the
    # "true" codes of the target chunk. Where episodes share one start state (Kitchen), a
    # window that cannot tell the modes apart makes the sampled-code offset move every draw
    # to one compromise action; "true" keeps the drawn mode (docs/results.md).
    offset_codes: str = "sampled"
    focal_gamma: float = 2.0
    autoregressive: bool = False  # secondary codes conditioned on the primary
    offset: bool = True
    head_hidden: int = 256

    def validate(self) -> None:
        _positive(self, "obs_window", "n_layer", "n_head", "n_embd", "head_hidden")
        if self.n_embd % self.n_head:
            raise UsageError("n_embd must be a multiple of n_head")
        _choice(self, "offset_codes", OFFSET_CODES)
        _dropout(self)
        _non_negative(self, "beta", "primary_weight", "offset_weight", "focal_gamma")


@dataclass
class TrainConfig:
    """The policy's optimisation."""

    steps: int = 20000
    batch_size: int = 256
    # Above the paper's 5.5e-5: the CPU budget allows ~300 epochs, not the paper's 2000.
    lr: float = 3e-4
    weight_decay: float = 2e-4
    warmup_steps: int = 500
    grad_clip: float = 1.0
    checkpoint_every: int = 2000
    keep_checkpoints: int = 2  # the newest ones stay on disk; more allow choosing one later
    log_every: int = 50
    holdout_fraction: float = 0.0
    seed: int = 0
    # Closed-loop evaluation every this many steps in the data's environment, keeping the
    # best policy in policy/best/ (0 = off).
    eval_every: int = 0
    eval_episodes: int = 20
    # First environment seed of those evaluations: a range apart from `vqbet eval`'s default
    # (100000..), so the checkpoint is not chosen on the seeds its results are reported on.
    eval_seed: int = 200000
    # "bf16": the forward pass's matrix products in bfloat16 (autocast); weights stay float32.
    precision: str = "fp32"

    def validate(self) -> None:
        _positive(
            self,
            "steps",
            "batch_size",
            "checkpoint_every",
            "keep_checkpoints",
            "log_every",
            "eval_episodes",
        )
        if self.eval_every < 0:
            raise UsageError("TrainConfig.eval_every must be >= 0 (0 turns evaluation off)")
        if self.eval_seed < 0:
            raise UsageError("TrainConfig.eval_seed must be >= 0")
        _rate(self, "lr")
        _non_negative(self, "weight_decay", "warmup_steps", "grad_clip", "seed")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise UsageError("TrainConfig.holdout_fraction must be in [0, 1)")
        if self.precision not in PRECISIONS:
            raise UsageError(f"TrainConfig.precision must be fp32 or bf16, not '{self.precision}'")


@dataclass
class BCConfig:
    """Behaviour cloning baseline: an MLP from the observation window to the action chunk."""

    obs_window: int = 5  # h
    chunk: int = 5  # action chunk length n
    # 512 units with dropout 0.1: on PushT's human demos this doubled the final coverage of
    # 256 units without dropout (0.54 against 0.26 on 50 selection seeds; docs/results.md).
    hidden: int = 512
    layers: int = 3  # hidden layers
    dropout: float = 0.1

    def validate(self) -> None:
        _positive(self, "obs_window", "chunk", "hidden", "layers")
        _dropout(self)


@dataclass
class BeTConfig:
    """Behavior Transformer baseline: k-means action bins, a GPT, bin and offset heads."""

    obs_window: int = 5  # h
    chunk: int = 5  # action chunk length n
    bins: int = 24  # k-means centres k
    kmeans_iters: int = 100  # Lloyd iterations at most (it stops once assignments settle)
    kmeans_seed: int = 0
    n_layer: int = 6
    n_head: int = 6
    n_embd: int = 120
    dropout: float = 0.1
    head_hidden: int = 256
    focal_gamma: float = 2.0
    # Offsets are regressed (MSE) in normalised action units, where residuals are small.
    offset_weight: float = 10.0

    def validate(self) -> None:
        _positive(
            self,
            "obs_window",
            "chunk",
            "bins",
            "kmeans_iters",
            "n_layer",
            "n_head",
            "n_embd",
            "head_hidden",
        )
        if self.n_embd % self.n_head:
            raise UsageError("BeTConfig.n_embd must be a multiple of n_head")
        _dropout(self)
        _non_negative(self, "focal_gamma", "offset_weight", "kmeans_seed")


@dataclass
class DiffusionConfig:
    """Diffusion Policy baseline (Chi et al. 2023): an action chunk denoised, conditioned on
    the observation window. The method's name (diffusion-c, diffusion-t) sets `backbone`."""

    obs_window: int = 2
    chunk: int = 8  # predicted action chunk length n
    backbone: str = "conv"  # "conv" (FiLM temporal U-Net) or "transformer" (cross-attention)
    train_steps: int = 100  # diffusion steps of training (DDPM)
    inference_steps: int = 10  # DDIM steps at inference (DDPM always uses all train_steps)
    scheduler: str = "ddim"  # "ddim" (deterministic, eta = 0) or "ddpm" (ancestral)
    hidden: int = 256  # channels of the U-Net / width of the transformer
    beta_schedule: str = "squaredcos"  # or "linear" (beta_start .. beta_end)
    beta_start: float = 1e-4
    beta_end: float = 0.02
    # Predicted clean chunks are clipped to +-clip_sample (normalised units); 0 = no clipping.
    # Actions are standardised (not scaled to [-1, 1] as in the paper), hence a wide bound.
    clip_sample: float = 5.0
    # conv: U-Net levels (the chunk is halved between levels), kernel size, norm groups.
    levels: int = 2
    kernel: int = 5
    groups: int = 8
    # transformer: decoder layers and attention heads.
    n_layer: int = 4
    n_head: int = 4
    dropout: float = 0.0
    # Training keeps a moving average of the weights and saves that (Chi et al.: power
    # 0.75, at most 0.9999; train/average.py). 0 trains and saves the raw weights.
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999

    def validate(self) -> None:
        _choice(self, "backbone", DIFFUSION_BACKBONES)
        _choice(self, "scheduler", DIFFUSION_SCHEDULERS)
        _choice(self, "beta_schedule", BETA_SCHEDULES)
        _positive(self, "obs_window", "chunk", "train_steps", "inference_steps", "hidden")
        if self.inference_steps > self.train_steps:
            raise UsageError("DiffusionConfig.inference_steps must be <= train_steps")
        if not 0 < self.beta_start <= self.beta_end < 1:
            raise UsageError("DiffusionConfig needs 0 < beta_start <= beta_end < 1")
        if self.clip_sample < 0:
            raise UsageError("DiffusionConfig.clip_sample must be >= 0 (0 = no clipping)")
        _dropout(self)
        if not self.ema_power >= 0 or not 0 <= self.ema_max_decay < 1:
            raise UsageError("DiffusionConfig needs ema_power >= 0 and ema_max_decay in [0, 1)")
        if self.backbone == "conv":
            _positive(self, "levels", "kernel", "groups")
            if self.kernel % 2 == 0:
                raise UsageError("DiffusionConfig.kernel must be odd")
            if self.hidden % self.groups:
                raise UsageError("DiffusionConfig.hidden must be a multiple of groups")
        else:
            _positive(self, "n_layer", "n_head")
            if self.hidden % self.n_head:
                raise UsageError("DiffusionConfig.hidden must be a multiple of n_head")
            if self.hidden % 2:
                raise UsageError("DiffusionConfig.hidden must be even")


TOKEN_LAYOUTS = ("", "driving")


@dataclass
class TokenConfig:
    """Typed-token observations (models/tokens.py): the observation vector is `layout`'s
    tokens ("driving": envs/driving/tokens.py), each type embedded `width` wide, then
    `layers` attention layers of `heads` heads across the step's tokens (0 layers: the
    objects' embeddings are only pooled). The empty layout: a plain state vector."""

    layout: str = ""
    width: int = 64
    layers: int = 2
    heads: int = 4
    dropout: float = 0.0

    @property
    def enabled(self) -> bool:
        return bool(self.layout)

    def validate(self) -> None:
        _choice(self, "layout", TOKEN_LAYOUTS)
        _positive(self, "width", "heads")
        _non_negative(self, "layers")
        if self.width % self.heads:
            raise UsageError("TokenConfig.width must be a multiple of heads")
        _dropout(self)


@dataclass
class ObservationConfig:
    """What a policy observes: named parts of the episode store, each with its encoder.

    No cameras (the default): one state vector, the store's observation key, as the
    low-dimensional tasks have it. With cameras: each camera key's uint8 images through the
    image encoder, beside the `state` keys (proprioception, e.g. PushT's `agent_pos`),
    concatenated per step into the features the policy's model reads.
    """

    cameras: list[str] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    tokens: TokenConfig = field(default_factory=TokenConfig)

    @property
    def has_cameras(self) -> bool:
        return bool(self.cameras)

    @property
    def has_tokens(self) -> bool:
        return self.tokens.enabled

    def validate(self) -> None:
        for label, keys in (("cameras", self.cameras), ("state", self.state)):
            if not isinstance(keys, list) or not all(isinstance(k, str) and k for k in keys):
                raise UsageError(f"ObservationConfig.{label} must be a list of store keys")
        named = self.cameras + self.state
        repeated = sorted({k for k in named if named.count(k) > 1})
        if repeated:
            raise UsageError(f"ObservationConfig names {', '.join(repeated)} more than once")
        self.tokens.validate()
        if self.has_tokens and self.cameras:
            raise UsageError("ObservationConfig takes cameras or tokens, not both")
        if self.state and not self.cameras:
            raise UsageError(
                "ObservationConfig.state names parts beside cameras; without cameras the "
                "policy reads the store's observation key"
            )


@dataclass
class BESOConfig:
    """BESO (Reuss et al. 2023), the goal-conditioned score-based diffusion policy: an action
    chunk denoised over a continuous noise level sigma with Karras et al.'s (EDM)
    preconditioning, sampled in a few deterministic steps, by a transformer that attends to
    the goal and observation tokens. The method's name sets `guided`: c-beso conditions on
    the goal; cfg-beso also learns the policy without it (the goal dropped from a share
    `goal_dropout` of the training rows) and samples with classifier-free guidance,
    D = D(no goal) + guidance * (D(goal) - D(no goal)): guidance 1 is the conditioned
    model, 0 the unconditioned one."""

    obs_window: int = 2
    chunk: int = 8
    hidden: int = 256  # width of the transformer
    n_layer: int = 4
    n_head: int = 4
    dropout: float = 0.0
    sigma_data: float = 0.5  # the actions' scale after normalisation (EDM's sigma_data)
    sigma_min: float = 0.001
    sigma_max: float = 80.0
    rho: float = 7.0  # the sampling schedule's curvature (Karras et al.)
    # Training noise levels: log sigma ~ N(sigma_mean, sigma_std) (EDM's P_mean, P_std).
    sigma_mean: float = -1.2
    sigma_std: float = 1.2
    sampling_steps: int = 3  # BESO's few steps (Euler, deterministic)
    guided: bool = False
    goal_dropout: float = 0.1
    guidance: float = 1.5
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999

    def validate(self) -> None:
        _positive(self, "obs_window", "chunk", "hidden", "n_layer", "n_head", "sampling_steps")
        if self.hidden % self.n_head:
            raise UsageError("BESOConfig.hidden must be a multiple of n_head")
        _dropout(self)
        _rate(self, "sigma_data", "sigma_min", "sigma_max", "rho", "sigma_std")
        if self.sigma_min >= self.sigma_max:
            raise UsageError("BESOConfig needs sigma_min < sigma_max")
        if not 0.0 <= self.goal_dropout < 1.0:
            raise UsageError("BESOConfig.goal_dropout must be in [0, 1)")
        _non_negative(self, "guidance", "ema_power")
        if not math.isfinite(self.sigma_mean):
            raise UsageError("BESOConfig.sigma_mean must be a finite number")


@dataclass
class GoalConfig:
    """Goal conditioning (the paper's conditional formulation): the policy's model reads
    `window` goal observations as tokens before its observation window.

    `window` 0 (the default): unconditional. In training the goal is taken from the same
    episode by hindsight: `final`, its last `window` observations (the paper's o[N-g:N]),
    `future`, a segment ending at a step drawn uniformly after the window's last step
    (every goal observation lies in that future), or `subgoal`, the segment ending where
    the episode next reaches one of its environment's named sub-goals (Kitchen: a task
    done), its last steps where none is left, `sequence`, the steps where the episode first
    reached each of its sub-goals, in that order (which tasks, and in which order), or
    `scene`, where the environment builds its commanded goals from each scene (BlockPush),
    the goal it would build for the episode's first observation and the command the
    episode fulfilled. At evaluation a goal is commanded.
    """

    window: int = 0  # g
    source: str = "final"

    @property
    def conditioned(self) -> bool:
        return self.window > 0

    def validate(self) -> None:
        if not isinstance(self.window, int) or self.window < 0:
            raise UsageError("GoalConfig.window must be an integer >= 0")
        _choice(self, "source", GOAL_SOURCES)


@dataclass
class RunConfig:
    """Everything a run was made with.

    `method` picks the policy (a name of `vqbet_cli.models.methods`); each method reads
    its own section: VQ-BeT `policy` (and `tokenizer`), the baselines `bc`, `bet`,
    `diffusion` and `beso`. The diffusion section's values are checked by the method that reads it,
    once its name has set the backbone.
    """

    data: str = ""
    tokenizer: TokenizerConfig = field(default_factory=TokenizerConfig)
    policy: VQBeTConfig = field(default_factory=VQBeTConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    method: str = "vqbet"
    bc: BCConfig = field(default_factory=BCConfig)
    bet: BeTConfig = field(default_factory=BeTConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    beso: BESOConfig = field(default_factory=BESOConfig)
    # Share of the data's episodes the run trains on (a random subset fixed by train.seed),
    # for data-efficiency studies (`vqbet ablate --data-fraction`).
    data_fraction: float = 1.0
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    goal: GoalConfig = field(default_factory=GoalConfig)

    def validate(self) -> None:
        from vqbet_cli.models.methods import get_method

        if not 0.0 < self.data_fraction <= 1.0:
            raise UsageError("data_fraction must be in (0, 1]")

        self.tokenizer.validate()
        self.policy.validate()
        self.train.validate()
        self.bc.validate()
        self.bet.validate()
        self.observation.validate()
        self.goal.validate()
        if self.goal.conditioned and self.observation.has_tokens:
            raise UsageError("goal conditioning over token observations is not available yet")
        if self.goal.conditioned and self.observation.has_cameras:
            raise UsageError(
                "goal conditioning over camera observations is not available yet; "
                "goals take state observations"
            )
        method = get_method(self.method)  # an unknown name is refused, listing the known ones
        if method.needs_goal and not self.goal.conditioned:
            raise UsageError(
                f"method {method.name} trains goal-conditioned only: set a goal window"
                " (--goal-window G)"
            )


def _positive(cfg: object, *names: str) -> None:
    for name in names:
        if getattr(cfg, name) < 1:
            raise UsageError(f"{type(cfg).__name__}.{name} must be >= 1")


def _non_negative(cfg: object, *names: str) -> None:
    for name in names:
        value = getattr(cfg, name)
        if not (math.isfinite(value) and value >= 0):
            raise UsageError(f"{type(cfg).__name__}.{name} must be a finite number >= 0")


def _rate(cfg: object, *names: str) -> None:
    for name in names:
        value = getattr(cfg, name)
        if not (math.isfinite(value) and value > 0):
            raise UsageError(f"{type(cfg).__name__}.{name} must be a finite number > 0")


def _choice(cfg: object, name: str, options: tuple[str, ...]) -> None:
    value = getattr(cfg, name)
    if value not in options:
        raise UsageError(
            f"{type(cfg).__name__}.{name} must be one of {', '.join(options)}, not {value!r}"
        )


def _dropout(cfg: object) -> None:
    if not 0.0 <= cfg.dropout < 1.0:  # type: ignore[attr-defined]
        raise UsageError(f"{type(cfg).__name__}.dropout must be in [0, 1)")


def to_dict(cfg: object) -> dict[str, Any]:
    """A config as plain YAML-safe values (tuples become lists)."""
    return _plain(dataclasses.asdict(cfg))  # type: ignore[call-overload]


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def from_dict(cls: type[T], data: dict[str, Any] | None) -> T:
    """Build a config from a mapping, refusing unknown fields and values of the wrong type.

    Typos and wrong types must not pass silently: a string where a number belongs would
    otherwise surface as a failure deep inside training.
    """
    data = dict(data or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise UsageError(f"unknown {cls.__name__} field(s): {', '.join(unknown)}")
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in data.items():
        sub = fields[name].default_factory  # type: ignore[misc]
        if dataclasses.is_dataclass(sub):
            if not isinstance(value, dict):
                raise UsageError(f"{cls.__name__}.{name} must be a mapping of fields")
            value = from_dict(sub, value)  # type: ignore[arg-type]
        else:
            value = _typed(f"{cls.__name__}.{name}", hints[name], value)
        values[name] = value
    return cls(**values)


def _typed(label: str, hint: Any, value: Any) -> Any:
    """`value` checked against a field's annotation (plain and optional scalars only)."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if value is None and type(None) in options:
        return value
    scalars = [option for option in options if option in (bool, int, float, str)]
    if len(scalars) != 1:
        return value  # containers and free-form mappings are checked where they are read
    kind = scalars[0]
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise UsageError(f"{label} must be true or false, not {value!r}")
    if kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise UsageError(f"{label} must be an integer, not {value!r}")
    if kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return value
        # YAML 1.1 reads 3e-4 (no dot) as a string; such a number is what was meant.
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise UsageError(f"{label} must be a number, not {value!r}")
    if isinstance(value, str):
        return value
    raise UsageError(f"{label} must be a string, not {value!r}")


def load_yaml(path: Path) -> dict[str, Any]:
    import yaml  # here: the command line's help texts read the configs' classes, not YAML

    try:
        data = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError as exc:
        raise UsageError(f"{path}: no such config file") from exc
    except yaml.YAMLError as exc:
        raise UsageError(f"{path}: not valid YAML ({exc})") from exc
    if data is not None and not isinstance(data, dict):
        raise UsageError(f"{path}: a config must be a mapping")
    return data or {}


def dump_yaml(data: dict[str, Any]) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False)
