from __future__ import annotations

from pathlib import Path

import pytest

from tests.train.conftest import TINY_CONFIG, make_store


@pytest.fixture
def tiny_data(tmp_path: Path) -> Path:
    return make_store(tmp_path / "tiny.zarr")


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY_CONFIG)
    return path
