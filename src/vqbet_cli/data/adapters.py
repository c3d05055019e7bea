"""How a general dataset format yields one environment's policy observation.

A Diffusion Policy replay buffer, for example, holds an environment's raw arrays; the
environment's package says how to recognise its stores and build the observation its
policies take, and `vqbet data import` applies it (see `EnvSpec.import_adapter`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ImportAdapter:
    env: str  # recorded as the imported store's environment
    fps: float | None  # its control rate
    # Whether an opened source store (an `EpisodeStore`) holds this environment's arrays.
    recognises: Callable[[Any], bool]
    # One episode's arrays -> its observation, stored as `obs`.
    observation: Callable[[Mapping[str, Any]], Any]
    # One episode's arrays -> further observation parts, stored under their names (the
    # proprioception a camera policy reads beside its frames).
    parts: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None
