from __future__ import annotations

import json
import subprocess
import sys

import pytest
import typer

from vqbet_cli.cli.app import app

HEAVY_MODULES = ("torch", "zarr", "numpy", "pymunk", "shapely", "gymnasium", "safetensors")
TOP_LEVEL = [
    "data",
    "tokenize",
    "train",
    "eval",
    "rollout",
    "ablate",
    "benchmark",
    "deploy",
    "zoo",
    "quickstart",
]


def _command_paths() -> list[list[str]]:
    paths: list[list[str]] = []

    def walk(command: object, prefix: list[str]) -> None:
        paths.append(prefix)
        if hasattr(command, "commands"):
            for name, sub in command.commands.items():
                walk(sub, [*prefix, name])

    walk(typer.main.get_command(app), [])
    return paths


def test_the_whole_command_surface_exists() -> None:
    group = typer.main.get_command(app)
    assert sorted(group.commands) == sorted(TOP_LEVEL)
    assert sorted(group.commands["data"].commands) == sorted(
        ["inspect", "validate", "import", "export", "download", "replay", "collect"]
    )


@pytest.mark.parametrize("path", _command_paths(), ids=lambda p: " ".join(p) or "vqbet")
def test_every_command_has_help_with_an_example(cli, path: list[str]) -> None:
    result = cli(*path, "--help")
    assert result.code == 0
    assert "Usage:" in result.stdout
    command = typer.main.get_command(app)
    for name in path:
        command = command.commands[name]
    if not hasattr(command, "commands"):
        assert "Example:" in result.stdout


@pytest.mark.parametrize("group", [[], ["data"], ["zoo"]], ids=lambda p: " ".join(p) or "vqbet")
def test_a_group_without_its_command_shows_help_and_no_empty_error(cli, group) -> None:
    result = cli(*group)
    assert result.code == 2
    assert "Usage:" in result.stdout
    assert "error" not in result.stderr


def test_help_imports_no_heavy_module() -> None:
    """`--help` must stay fast: the command bodies import the heavy libraries, not the app."""
    script = (
        "import sys, json, contextlib, io\n"
        "from vqbet_cli.cli.app import run\n"
        f"paths = {json.dumps(_command_paths())}\n"
        "for p in paths:\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        assert run([*p, '--help']) == 0, p\n"
        f"print(json.dumps([m for m in {list(HEAVY_MODULES)!r} if m in sys.modules]))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_usage_errors_are_one_line_with_exit_code_2(cli) -> None:
    result = cli("data", "inspect")
    assert result.code == 2 and result.stderr.startswith("error: ")
    assert result.stderr.count("\n") == 1
    result = cli("frobnicate")
    assert result.code == 2 and "No such command" in result.stderr


def test_a_refused_read_or_write_is_one_line_with_exit_code_74(cli, monkeypatch) -> None:
    import vqbet_cli.cli.app as app_module

    def disk_full(**_: object) -> None:
        raise OSError(28, "No space left on device", "/data/out.zarr")

    monkeypatch.setattr(app_module, "app", disk_full)
    result = cli("data", "inspect", "x")
    assert result.code == 74
    assert result.stderr == "error: /data/out.zarr: No space left on device\n"


def test_a_full_disk_names_the_store_being_written(cli, dp_store, tmp_path, monkeypatch) -> None:
    from tests.data.test_store import fill_disk_under

    out = tmp_path / "out" / "pusht.zarr"
    fill_disk_under(monkeypatch, tmp_path / "out")
    result = cli("data", "import", dp_store, "--format", "diffusion-policy", "--out", out)
    assert result.code == 74
    assert result.stderr == f"error: {out}: No space left on device\n"
    assert list((tmp_path / "out").iterdir()) == []  # no partial store left behind


def test_a_copy_that_fills_the_disk_names_the_file_written_not_its_source(cli, monkeypatch) -> None:
    import errno

    import vqbet_cli.cli.zoo as zoo_cli

    def copy_fails(*_: object) -> None:
        # shutil's sendfile copy names its source first and the file it writes second.
        raise OSError(errno.ENOSPC, "No space left on device", "/runs/a/w", None, "/zoo/x/w")

    monkeypatch.setattr(zoo_cli, "_models", copy_fails)
    result = cli("zoo", "list")
    assert (result.code, result.stderr) == (74, "error: /zoo/x/w: No space left on device\n")


def test_a_refusal_that_names_no_file_names_the_command(cli, monkeypatch) -> None:
    import errno

    import vqbet_cli.cli.zoo as zoo_cli

    def disk_full() -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(zoo_cli, "_models", disk_full)
    result = cli("zoo", "list", "--json")
    assert result.code == 74
    assert result.stderr == (
        "error: No space left on device (while running `vqbet zoo list`; the system named "
        "no file, set VQBET_DEBUG=1 for the traceback)\n"
    )


def test_a_refused_read_of_a_store_names_the_file_and_exits_74(cli, dp_store, monkeypatch) -> None:
    import io
    from pathlib import Path

    real_open = io.open

    def refuse_chunks(file: object, mode: str = "r", *args: object, **kwargs: object):
        if isinstance(file, str | Path) and Path(file).parent.name == "action":
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(io, "open", refuse_chunks)
    result = cli("data", "validate", dp_store)
    assert result.code == 74
    assert result.stderr.startswith(f"error: {dp_store / 'data' / 'action'}/")
    assert result.stderr.endswith(": Permission denied\n")


def test_version(cli) -> None:
    from vqbet_cli import __version__

    result = cli("--version")
    assert result.code == 0 and result.stdout.strip() == f"vqbet {__version__}"


def test_console_script_module_entry_point(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "vqbet_cli", "data", "inspect", str(tmp_path / "missing.zarr")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 3
    assert proc.stderr == f"error: {tmp_path / 'missing.zarr'}: no such file or directory\n"
    assert proc.stdout == ""
