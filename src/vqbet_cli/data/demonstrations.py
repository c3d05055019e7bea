"""What the stages train on: action chunks and observation windows, as index arithmetic."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from vqbet_cli.config import ObservationConfig, RunConfig
from vqbet_cli.data.store import EpisodeStore, episode_starts
from vqbet_cli.data.windows import window_step_indices
from vqbet_cli.distributed import World, rank_seed
from vqbet_cli.errors import DataError


@dataclass
class Demonstrations:
    """Observations and actions of a store, in memory, with its episode boundaries."""

    obs: np.ndarray  # (N, O) float32
    actions: np.ndarray  # (N, A) float32
    episode_ends: np.ndarray  # (E,) int64
    fingerprint: str
    env: str | None
    path: str
    # With cameras (ObservationConfig): each camera's frames (N, H, W, 3) uint8, decoded
    # once and kept as they are stored; `obs` then holds the state parts side by side.
    frames: dict[str, np.ndarray] = field(default_factory=dict)
    # The observation parts' names and per-step shapes, in the order the policy reads them.
    parts: dict[str, tuple[int, ...]] = field(default_factory=dict)

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def episode_starts(self) -> np.ndarray:
        """Global index (E,) of each episode's first step."""
        return episode_starts(self.episode_ends)

    @property
    def obs_dim(self) -> int:
        return int(self.obs.shape[1])

    @property
    def action_dim(self) -> int:
        return int(self.actions.shape[1])


def role_key(store: EpisodeStore, role: str, fallback: str) -> str:
    keys = store.role(role)
    if len(keys) > 1:
        raise DataError(f"{store.path}: several {role} keys {keys}; this version takes one")
    if keys:
        return keys[0]
    if fallback in store.keys:
        return fallback
    raise DataError(f"{store.path}: no {role} key (attribute {role}_keys, or a key '{fallback}')")


def load_demonstrations(
    path: Path | str, observation: ObservationConfig | None = None
) -> Demonstrations:
    """Read a store's observation and action keys, refusing non-finite values.

    `observation` with cameras: its camera keys' frames and its state keys instead of the
    store's observation key (the tokenizer stage, which needs actions only, passes none)."""
    store = EpisodeStore.open(path)
    action_key = role_key(store, "action", "action")
    actions = _finite_rows(store, action_key, path)
    if observation is None or not observation.has_cameras:
        obs_key = role_key(store, "obs", "obs")
        obs = _finite_rows(store, obs_key, path)
        frames: dict[str, np.ndarray] = {}
        parts = {obs_key: (obs.shape[1],)}
    else:
        fit_observation(observation, path)
        frames = {key: _camera_frames(store, key, path) for key in observation.cameras}
        states = [_finite_rows(store, key, path) for key in observation.state]
        obs = (
            np.concatenate(states, axis=1)
            if states
            else np.zeros((store.n_steps, 0), dtype=np.float32)
        )
        parts = {key: tuple(value.shape[1:]) for key, value in frames.items()}
        parts.update({key: (s.shape[1],) for key, s in zip(observation.state, states, strict=True)})
    return Demonstrations(
        obs=obs,
        actions=actions,
        episode_ends=store.episode_ends,
        fingerprint=store.fingerprint(),
        env=store.env,
        path=str(path),
        frames=frames,
        parts=parts,
    )


def fit_observation(observation: ObservationConfig, path: Path | str) -> ObservationConfig:
    """`observation` checked against a store: every camera key holds uint8 frames of one
    size (which becomes the encoder's `image_size`), every state key exists; one clear
    refusal otherwise. Token observations must be as wide as their layout. Without cameras
    it is returned as it is."""
    import dataclasses

    if observation.has_tokens:
        _check_token_width(observation, path)
        return observation
    if not observation.has_cameras:
        return observation
    store = EpisodeStore.open(path)
    sizes = {}
    for key in observation.cameras:
        if key not in store.keys:
            images = ", ".join(store.role("image")) or "none"
            raise DataError(f"{path}: no camera key '{key}' (image keys: {images})")
        array = store.array(key)
        if array.dtype != np.uint8 or array.ndim != 4 or array.shape[-1] != 3:
            raise DataError(
                f"{path}: data/{key} is not a camera's frames: {array.dtype} of shape "
                f"{tuple(array.shape[1:])} per step (expected uint8 H x W x 3)"
            )
        sizes[key] = tuple(int(side) for side in array.shape[1:3])
    if len(set(sizes.values())) > 1:
        listed = ", ".join(f"{k} {h}x{w}" for k, (h, w) in sizes.items())
        raise DataError(f"{path}: the cameras' frames differ in size ({listed}); one encoder size")
    for key in observation.state:
        if key not in store.keys:
            raise DataError(f"{path}: no state key '{key}' (keys: {', '.join(store.keys)})")
    size = next(iter(sizes.values()))
    encoder = observation.encoder
    if encoder.crop > min(size):
        raise DataError(
            f"{path}: frames are {size[0]}x{size[1]}, smaller than the encoder's crop "
            f"{encoder.crop} (set observation.encoder.crop)"
        )
    return dataclasses.replace(observation, encoder=dataclasses.replace(encoder, image_size=size))


def _check_token_width(observation: ObservationConfig, path: Path | str) -> None:
    """Refuse a store whose observations are not as wide as the token layout."""
    from vqbet_cli.models.tokens import token_layout

    store = EpisodeStore.open(path)
    key = role_key(store, "obs", "obs")
    width = int(np.prod(store.array(key).shape[1:]))
    layout = token_layout(observation.tokens)
    if width != layout.width:
        raise DataError(
            f"{path}: the {observation.tokens.layout} token layout takes observations of"
            f" {layout.width} numbers; data/{key} has {width}"
        )


def _finite_rows(store: EpisodeStore, key: str, path: Path | str) -> np.ndarray:
    """One key's steps as float32 rows (N, D), refusing NaN and inf and a short array."""
    _check_length(store, key, path)
    value = store.read(key).astype(np.float32)
    value = value.reshape(len(value), -1)
    bad = ~np.isfinite(value).all(axis=1)
    if bad.any():
        raise DataError(f"{path}: data/{key} holds NaN or inf at step {int(np.argmax(bad))}")
    return value


def _camera_frames(store: EpisodeStore, key: str, path: Path | str) -> np.ndarray:
    """One camera's frames (N, H, W, 3) uint8, as stored: decoded once, never converted
    (`fit_observation` has checked the key)."""
    _check_length(store, key, path)
    return store.read(key)


def _check_length(store: EpisodeStore, key: str, path: Path | str) -> None:
    steps = store.array(key).shape[0]
    if steps != store.n_steps:
        raise DataError(f"{path}: data/{key} has {steps} steps, the episodes have {store.n_steps}")


def episode_pool(n_episodes: int, fraction: float, seed: int) -> np.ndarray:
    """The episodes a run may use: all, or a random `fraction` of them (at least one) fixed
    by `seed`, sorted. Both stages of a run draw the same pool."""
    if fraction >= 1.0:
        return np.arange(n_episodes)
    keep = max(1, int(round(n_episodes * fraction)))
    return np.sort(np.random.default_rng([seed, 1]).permutation(n_episodes)[:keep])


def split_episodes(
    n_episodes: int, holdout_fraction: float, seed: int, pool: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Episode indices for training and held out, a fixed random split for a seed (of the
    `pool` of episodes where given, else of all)."""
    if pool is not None:
        train, hold = split_episodes(len(pool), holdout_fraction, seed)
        return pool[train], pool[hold]
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_hold = int(round(n_episodes * holdout_fraction))
    if holdout_fraction > 0 and n_hold == 0 and n_episodes > 1:
        n_hold = 1
    return np.sort(order[n_hold:]), np.sort(order[:n_hold])


def policy_split(n_episodes: int, cfg: RunConfig) -> tuple[np.ndarray, np.ndarray]:
    """The episodes a run's policy trains on and those it holds out, from its pool."""
    pool = episode_pool(n_episodes, cfg.data_fraction, cfg.train.seed)
    return split_episodes(n_episodes, cfg.train.holdout_fraction, cfg.train.seed, pool)


def step_windows(episode_ends: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """(episode, step) rows for every step of the chosen episodes."""
    lengths = np.diff(np.concatenate([[0], episode_ends]))
    rows = [np.stack([np.full(lengths[e], e), np.arange(lengths[e])], axis=1) for e in episodes]
    return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 2), np.int64)


def chunk_indices(episode_ends: np.ndarray, windows: np.ndarray, chunk: int) -> np.ndarray:
    """Global indices (N, chunk) of the action chunk starting at each (episode, step);
    past the episode's end the last action repeats."""
    return window_step_indices(episode_ends, windows, chunk)


def policy_indices(
    episode_ends: np.ndarray, windows: np.ndarray, obs_window: int, chunk: int
) -> tuple[np.ndarray, np.ndarray]:
    """For windows ending at each (episode, step): observation indices (N, h) and, for each
    of the h positions, its action chunk's indices (N, h, n). The first observation repeats
    before the episode's start, the last action after its end."""
    starts = windows.copy()
    starts[:, 1] -= obs_window - 1
    obs_idx = window_step_indices(episode_ends, starts, obs_window)
    positions = np.repeat(starts, obs_window, axis=0)
    positions[:, 1] += np.tile(np.arange(obs_window), len(starts))
    act_idx = window_step_indices(episode_ends, positions, chunk)
    return obs_idx, act_idx.reshape(len(starts), obs_window, chunk)


class BatchSampler:
    """Random batches of rows drawn with a torch generator whose state can be saved.

    `world`: a process of a distributed training draws only from its shard, rows rank,
    rank + processes, ..., with a generator of its own (`rank_seed`)."""

    def __init__(self, n: int, batch_size: int, seed: int, world: World | None = None) -> None:
        world = world or World()
        self.rows = torch.arange(world.rank, n, world.size)
        if len(self.rows) == 0:
            raise DataError("no training samples: the data has no steps in the training split")
        self.batch_size = batch_size
        self.generator = torch.Generator().manual_seed(rank_seed(seed, world))
        self._order = torch.empty(0, dtype=torch.long)
        self._pos = 0

    def next(self) -> torch.Tensor:
        """The next batch of row indices; an epoch is a fresh permutation."""
        if self._pos + self.batch_size > len(self._order):
            self._order = self.rows[torch.randperm(len(self.rows), generator=self.generator)]
            self._pos = 0
        batch = self._order[self._pos : self._pos + self.batch_size]
        self._pos += self.batch_size
        return batch

    def state(self) -> dict[str, torch.Tensor]:
        return {
            "generator": self.generator.get_state(),
            "order": self._order.clone(),
            "pos": torch.tensor(self._pos),
        }

    def load_state(self, state: dict[str, torch.Tensor]) -> None:
        self.generator.set_state(state["generator"])
        self._order = state["order"].clone()
        self._pos = int(state["pos"])


# ----- stage 1: the tokenizer ---------------------------------------------------------------
def tokenizer_chunks(demos: Demonstrations, episodes: np.ndarray, chunk: int) -> np.ndarray:
    idx = chunk_indices(demos.episode_ends, step_windows(demos.episode_ends, episodes), chunk)
    return demos.actions[idx]  # (N, n, A)


def tokenizer_split(demos: Demonstrations, cfg: RunConfig) -> tuple[np.ndarray, np.ndarray]:
    """The episodes a run's tokenizer trains on and those it holds out, from its pool."""
    pool = episode_pool(demos.n_episodes, cfg.data_fraction, cfg.train.seed)
    tcfg = cfg.tokenizer
    return split_episodes(demos.n_episodes, tcfg.holdout_fraction, tcfg.seed, pool)
