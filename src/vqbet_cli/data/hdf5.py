"""Opening an HDF5 file to import (h5py is an optional extra): one clear line when h5py is
missing, the file is absent or it is not HDF5."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vqbet_cli.errors import DataError, NotAvailableError


def open_hdf5(source: Path, fmt: str, extra: str) -> tuple[Any, Any]:
    """(h5py, the open file) for `--format fmt`; `extra` is the package extra with h5py."""
    try:
        import h5py
    except ImportError as exc:
        raise NotAvailableError(
            f"reading HDF5 files (--format {fmt}) needs h5py: pip install h5py "
            f"(or pip install 'vqbet-cli[{extra}]')"
        ) from exc
    if not Path(source).is_file():
        raise DataError(f"{source}: no such file")
    try:
        return h5py, h5py.File(source, "r")
    except Exception as exc:  # OSError for a file that is not HDF5
        raise DataError(f"{source}: cannot read as HDF5 ({exc})") from exc
