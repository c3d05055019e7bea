"""The policy users run: raw observations in, actions in environment units out.

`load_policy` takes a run directory, a policy artefact folder, or a zoo name (`zoo:pusht`).
The returned `Policy` keeps the observation history, executes action chunks (closed loop
with averaging of overlapping predictions, or open loop) and samples its codes with its own
seeded generator, so the same seed gives the same actions. `eval`, `rollout` and `deploy`
all use this object.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vqbet_cli.errors import ArtifactError, UsageError
from vqbet_cli.models.vqbet import VQBeT

CHUNK_MODES = ("average", "receding")


@dataclass
class SamplingConfig:
    temperature: float = 1.0  # 0 = argmax
    chunk_mode: str = "average"  # closed loop with averaging, or "receding" (open loop)
    action_horizon: int | None = None  # receding: actions executed per prediction (default n)
    seed: int = 0

    def validate(self, chunk: int) -> None:
        if self.chunk_mode not in CHUNK_MODES:
            raise UsageError(f"chunk mode must be one of {', '.join(CHUNK_MODES)}")
        if self.temperature < 0:
            raise UsageError("temperature must be >= 0")
        if self.action_horizon is not None and not 1 <= self.action_horizon <= chunk:
            raise UsageError(f"action horizon must be between 1 and the chunk length {chunk}")


class Policy:
    """A trained VQ-BeT policy for one or many environments at once."""

    def __init__(
        self,
        model: VQBeT,
        info: dict[str, Any],
        sampling: SamplingConfig | None = None,
        device: str = "cpu",
    ) -> None:
        from vqbet_cli.train.stages import resolve_device

        self.model = model.eval()
        self.info = info
        self.device = resolve_device(device)
        self.model.to(self.device)
        self.model.tokenizer.to(self.device)
        self.sampling = sampling or SamplingConfig()
        self.chunk = model.tokenizer.cfg.chunk
        self.sampling.validate(self.chunk)
        self.obs_window = model.cfg.obs_window
        self.obs_dim, self.action_dim = model.obs_dim, model.tokenizer.action_dim
        self.last_codes: np.ndarray | None = None
        self.reset()

    @property
    def env(self) -> str | None:
        return self.info.get("env")

    def reset(self, batch_size: int = 1) -> None:
        """Forget the history; the next observation starts an episode for each of B envs."""
        self.batch_size = batch_size
        self.generator = torch.Generator(device=self.device).manual_seed(self.sampling.seed)
        # Preallocated buffers: history (B, h, O), recent chunks (B, n, n, A), queue (B, n, A).
        self._history = torch.zeros(batch_size, self.obs_window, self.obs_dim, device=self.device)
        self._chunks = torch.zeros(
            batch_size, self.chunk, self.chunk, self.action_dim, device=self.device
        )
        self._filled = torch.zeros(batch_size, dtype=torch.long, device=self.device)
        self._queue_left = 0
        self._step = 0

    @torch.inference_mode()
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions (B, A) for one observation of each environment (B, O)."""
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        if obs_t.shape != (self.batch_size, self.obs_dim):
            raise UsageError(
                f"expected observations of shape ({self.batch_size}, {self.obs_dim}),"
                f" got {tuple(obs_t.shape)}; call reset(batch_size) first"
            )
        self._push_history(obs_t)
        if self.sampling.chunk_mode == "receding":
            return self._act_receding()
        chunks, codes = self.model.predict(self._history, self.sampling.temperature, self.generator)
        self.last_codes = codes.cpu().numpy()
        # Row k of the ring holds the chunk predicted k steps ago; its entry k is for now.
        self._chunks = torch.roll(self._chunks, 1, dims=1)
        self._chunks[:, 0] = chunks
        self._filled = torch.clamp(self._filled + 1, max=self.chunk)
        k = torch.arange(self.chunk, device=self.device)
        now = self._chunks[:, k, k]  # (B, n, A): each past chunk's action for this step
        valid = (k[None, :] < self._filled[:, None]).to(now.dtype)[..., None]
        action = (now * valid).sum(1) / valid.sum(1)
        self._step += 1
        return action.cpu().numpy()

    def _act_receding(self) -> np.ndarray:
        horizon = self.sampling.action_horizon or self.chunk
        if self._queue_left == 0:
            chunks, codes = self.model.predict(
                self._history, self.sampling.temperature, self.generator
            )
            self.last_codes = codes.cpu().numpy()
            self._chunks[:, 0] = chunks
            self._queue_left = horizon
        action = self._chunks[:, 0, horizon - self._queue_left]
        self._queue_left -= 1
        self._step += 1
        return action.cpu().numpy()

    def _push_history(self, obs: torch.Tensor) -> None:
        if self._step == 0:
            # The first observation fills the window, as the training windows were padded.
            self._history[:] = obs[:, None]
        else:
            self._history = torch.roll(self._history, -1, dims=1)
            self._history[:, -1] = obs

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action (A,) for one environment's observation (O,)."""
        if self.batch_size != 1:
            self.reset(1)
        return self.act_batch(np.asarray(obs, dtype=np.float32)[None])[0]


def zoo_root() -> Path:
    """The zoo: inside the installed package, or at the top of a source checkout."""
    package = Path(__file__).resolve().parents[1]
    for candidate in (package / "zoo", package.parents[1] / "zoo"):
        if candidate.is_dir():
            return candidate
    return package / "zoo"


def resolve_policy_path(name: str | Path) -> Path:
    """A run dir, a folder holding policy/ and tokenizer/, or `zoo:NAME`."""
    from vqbet_cli.errors import UnknownNameError

    text = str(name)
    if text.startswith("zoo:"):
        zoo_name = text[4:]
        root = zoo_root()
        known = (
            sorted(p.name for p in root.iterdir() if (p / "policy").is_dir())
            if root.is_dir()
            else []
        )
        if zoo_name not in known:
            raise UnknownNameError("zoo model", zoo_name, known)
        return root / zoo_name
    path = Path(text)
    if not path.exists():
        raise ArtifactError(f"{path}: no such run or policy")
    return path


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
    checkpoint: int | None = None,
) -> Policy:
    """Load a trained policy (and its tokenizer), checking every file against its manifest.

    Without `sampling`: the folder's recommended sampling (sampling.yaml), else the defaults.
    `checkpoint`: the policy as saved at that training step of a run directory instead.
    """
    from vqbet_cli.train.runs import POLICY, TOKENIZER
    from vqbet_cli.train.stages import load_checkpoint_model, load_policy_model, load_tokenizer

    root = resolve_policy_path(path_or_zoo_name)
    sampling = sampling or default_sampling(root)
    if checkpoint is not None:
        model, info = load_checkpoint_model(root, checkpoint)
        return Policy(model, {**info, "path": f"{root}@step{checkpoint}"}, sampling, device)
    if not (root / POLICY / "manifest.json").exists():
        raise ArtifactError(f"{root}: has no trained policy (no {POLICY}/manifest.json)")
    if not (root / TOKENIZER / "manifest.json").exists():
        raise ArtifactError(f"{root}: has no tokenizer (no {TOKENIZER}/manifest.json)")
    tok, tok_manifest = load_tokenizer(root / TOKENIZER)
    model, info = load_policy_model(root / POLICY, tok, tok_manifest["content_hash"])
    return Policy(model, {**info, "path": str(root)}, sampling, device)
