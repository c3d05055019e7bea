"""The method registry: the one list of method names, and each method's config section."""

from __future__ import annotations

import pytest

from vqbet_cli.config import DiffusionConfig, RunConfig
from vqbet_cli.errors import UnknownNameError, UsageError
from vqbet_cli.models.methods import METHODS, get_method, method_names


def test_method_names_are_the_registry_in_its_order() -> None:
    assert method_names() == [
        "vqbet",
        "bc",
        "bet",
        "diffusion-c",
        "diffusion-t",
        "c-beso",
        "cfg-beso",
    ]
    assert method_names() == list(METHODS)
    known = "known: bc, bet, c-beso, cfg-beso, diffusion-c, diffusion-t, vqbet"
    with pytest.raises(UnknownNameError, match=known):
        get_method("gail")


def test_a_method_name_sets_the_fields_it_fixes() -> None:
    section = DiffusionConfig(hidden=64, n_head=2)
    run = RunConfig(method="diffusion-t", diffusion=section)
    assert get_method("diffusion-t").from_run(run).backbone == "transformer"
    assert get_method("diffusion-c").config(run).backbone == "conv"
    assert run.diffusion == section  # the run config itself is left as it was
    assert get_method("bc").config(run) == run.bc


def test_a_method_config_is_validated() -> None:
    with pytest.raises(UsageError, match="DiffusionConfig.hidden must be a multiple of groups"):
        get_method("diffusion-c").checked(DiffusionConfig(hidden=60))


def test_importing_the_registry_loads_no_heavy_module() -> None:
    import subprocess
    import sys

    script = (
        "import sys; import vqbet_cli.models.methods; "
        "print([m for m in ('torch', 'numpy', 'yaml') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
