"""Full check of an episode store: layout, chunk files, decodability and values."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.data.store import (
    EPISODE_ENDS,
    FORMAT_NAME,
    ROLE_ATTRS,
    SCHEMA_VERSION,
    layout_problems,
    missing_chunk_files,
    open_zarr_group,
)

# dtype kinds a store may hold: bool, integers, floats.
ALLOWED_KINDS = "biuf"


@dataclass(frozen=True)
class Problem:
    where: str
    what: str

    def __str__(self) -> str:
        return f"{self.where}: {self.what}"


def validate_store(path: Path, progress: Callable[[int], None] | None = None) -> list[Problem]:
    """Every problem found in the store at `path`; an empty list means it is valid.

    Raises DataError only when `path` is not a Zarr store at all.
    """
    group = open_zarr_group(Path(path))
    problems = [Problem("layout", p) for p in layout_problems(group)]
    problems += _attribute_problems(group)
    if "data" not in group:
        return problems
    problems += _image_problems(group)
    for section in ("data", "meta"):
        if section not in group:
            continue
        for key in sorted(group[section].array_keys()):
            arr = group[section][key]
            where = f"{section}/{key}"
            if arr.dtype.kind not in ALLOWED_KINDS:
                problems.append(Problem(where, f"unsupported dtype {arr.dtype}"))
                continue
            missing = missing_chunk_files(arr, Path(path))
            if missing:
                problems.append(
                    Problem(
                        where,
                        f"{len(missing)} chunk file(s) missing (first: {missing[0]}); "
                        "Zarr would silently read them as fill values",
                    )
                )
            problems += _value_problems(arr, where, progress if section == "data" else None)
    if EPISODE_ENDS in group and group[EPISODE_ENDS].dtype.kind not in "iu":
        problems.append(Problem(EPISODE_ENDS, "must hold integers"))
    return problems


def _attribute_problems(group: object) -> list[Problem]:
    attrs = dict(group.attrs)  # type: ignore[attr-defined]
    if attrs.get("format") != FORMAT_NAME:
        return []  # a foreign (e.g. Diffusion Policy) buffer: attributes are optional
    problems = []
    version = attrs.get("version")
    if not isinstance(version, int) or version > SCHEMA_VERSION:
        problems.append(
            Problem(
                "attributes",
                f"schema version {version!r} is not supported "
                f"(this tool reads up to {SCHEMA_VERSION})",
            )
        )
    keys = set(group["data"].array_keys()) if "data" in group else set()  # type: ignore[index,operator]
    for role in ROLE_ATTRS:
        for key in attrs.get(role, []):
            if key not in keys:
                problems.append(Problem("attributes", f"{role} names '{key}', not in data/"))
    fps = attrs.get("fps")
    if fps is not None and (not isinstance(fps, int | float) or fps <= 0):
        problems.append(Problem("attributes", f"fps must be a positive number, is {fps!r}"))
    return problems


def _image_problems(group: Any) -> list[Problem]:
    """Image keys hold camera frames: uint8 pixels, (steps, height, width, 1 or 3)."""
    attrs = dict(group.attrs)
    if attrs.get("format") != FORMAT_NAME:
        return []
    problems = []
    keys = set(group["data"].array_keys())
    for key in attrs.get("image_keys", []):
        if key not in keys:
            continue  # reported with the attributes
        arr = group["data"][key]
        where = f"data/{key}"
        if arr.dtype != np.uint8:
            problems.append(Problem(where, f"an image key must hold uint8 pixels, not {arr.dtype}"))
        if arr.ndim != 4 or arr.shape[-1] not in (1, 3):
            problems.append(
                Problem(
                    where,
                    f"an image key must be (steps, height, width, 1 or 3), is {arr.shape}",
                )
            )
    return problems


def _value_problems(
    arr: object, where: str, progress: Callable[[int], None] | None
) -> list[Problem]:
    """Decode every chunk; report corrupt chunks and non-finite values with their first step."""
    problems: list[Problem] = []
    rows = arr.chunks[0]  # type: ignore[attr-defined]
    n = arr.shape[0]  # type: ignore[attr-defined]
    bad_chunks: list[int] = []
    nonfinite_steps = 0
    first_nonfinite: int | None = None
    for start in range(0, n, rows):
        try:
            block = np.asarray(arr[start : start + rows])  # type: ignore[index]
        except Exception:  # zarr/numcodecs raise RuntimeError, ValueError, ...
            bad_chunks.append(start // rows)
            continue
        if block.dtype.kind == "f":
            bad = ~np.isfinite(block.reshape(block.shape[0], -1)).all(axis=1)
            if bad.any():
                nonfinite_steps += int(bad.sum())
                if first_nonfinite is None:
                    first_nonfinite = start + int(np.flatnonzero(bad)[0])
        if progress:
            progress(block.shape[0])
    if bad_chunks:
        first = bad_chunks[0]
        problems.append(
            Problem(
                where,
                f"{len(bad_chunks)} chunk(s) cannot be decoded (corrupt or truncated); "
                f"first holds steps {first * rows}..{min(n, (first + 1) * rows) - 1}",
            )
        )
    if nonfinite_steps:
        problems.append(
            Problem(
                where, f"NaN or inf in {nonfinite_steps} step(s), first at step {first_nonfinite}"
            )
        )
    return problems
