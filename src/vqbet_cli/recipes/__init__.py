"""Training recipes shipped with the package (run configs in YAML), by name."""

from __future__ import annotations

from pathlib import Path

from vqbet_cli.errors import UnknownNameError

RECIPES_DIR = Path(__file__).resolve().parent


def recipe_names() -> list[str]:
    return sorted(p.stem for p in RECIPES_DIR.glob("*.yaml"))


def recipe_path(name: str) -> Path:
    """The YAML file of a shipped recipe, usable as `vqbet train --config`."""
    path = RECIPES_DIR / f"{name}.yaml"
    if not path.exists():
        raise UnknownNameError("recipe", name, recipe_names())
    return path
