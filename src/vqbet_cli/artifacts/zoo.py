"""The zoo: trained models shipped with the package, named `zoo:NAME`."""

from __future__ import annotations

from pathlib import Path

from vqbet_cli.errors import ArtifactError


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
