"""Environments by name: one line per environment package, each giving its `EnvSpec`.

Adding an environment is one package under `envs/` plus one line in `_PACKAGES`
(docs/adding-an-environment.md walks through it).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any

from vqbet_cli.data.sources import RemoteDataset
from vqbet_cli.envs import ant, blockpush, driving, kitchen, pusht, ur3blockpush
from vqbet_cli.envs.spec import EnvSpec
from vqbet_cli.errors import UnknownNameError

_PACKAGES = (pusht, blockpush, kitchen, ur3blockpush, ant, driving)

# A package may register several entries (`SPECS`: one per observation mode).
ENVS: dict[str, EnvSpec] = {
    spec.name: spec for package in _PACKAGES for spec in getattr(package, "SPECS", (package.SPEC,))
}


def get_spec(name: str) -> EnvSpec:
    if name not in ENVS:
        raise UnknownNameError("environment", name, list(ENVS))
    return ENVS[name]


def make_env(name: str, **kwargs: Any) -> Any:
    """Construct a registered environment by its registry name."""
    return get_spec(name).make(**kwargs)


def camera_env(name: str | None) -> str | None:
    """The environment a policy trained on `name`'s camera frames runs in: the entry that
    serves `name`'s task with camera observations, else `name` itself."""
    spec = ENVS.get(name) if name is not None else None
    return spec.camera_env if spec is not None and spec.camera_env else name


def env_names() -> list[str]:
    return sorted(ENVS)


def dataset_source(name: str) -> RemoteDataset:
    """The published demonstrations of environment `name` (`vqbet data download NAME`)."""
    sources = {spec.name: spec.source for spec in ENVS.values() if spec.source is not None}
    if name not in sources:
        raise UnknownNameError("dataset", name, list(sources))
    return sources[name]


def import_formats() -> dict[str, Callable[..., Any]]:
    """Every `vqbet data import --format`: the general ones, which recognise each
    environment's stores through its import adapter, and each environment's own."""
    from vqbet_cli.data.importers import IMPORTERS

    adapters = tuple(spec.import_adapter for spec in ENVS.values() if spec.import_adapter)
    formats = {
        name: functools.partial(importer, adapters=adapters)
        if "adapters" in inspect.signature(importer).parameters
        else importer
        for name, importer in IMPORTERS.items()
    }
    for spec in ENVS.values():
        formats.update(spec.importers)
    return formats


def get_importer(name: str) -> Callable[..., Any]:
    formats = import_formats()
    if name not in formats:
        raise UnknownNameError("import format", name, list(formats))
    return formats[name]
