"""Run directories: `runs/<name>/` with its manifest, resolved config and stage artefacts."""

from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING

from vqbet_cli.artifacts.files import atomic_write_text, read_manifest, write_manifest
from vqbet_cli.config import RunConfig, dump_yaml, from_dict, load_yaml, to_dict
from vqbet_cli.errors import ArtifactError, UsageError

if TYPE_CHECKING:
    from vqbet_cli.data.demonstrations import Demonstrations

RUNS_ROOT = Path("runs")
TOKENIZER, POLICY, EVAL = "tokenizer", "policy", "eval"
# The training's lock (train/lock.py): hidden, so manifests and listings pass it by.
LOCK_FILE = ".lock"

# What artifacts.py's atomic writes leave when a kill cuts them off: a temporary file
# (mkstemp: ".NAME.XXXXXXXX.tmp") or folder (".NAME.XXXXXXXX.partial"), and the backup of a
# target being replaced (".NAME.old-PID").
_TEMPORARY = re.compile(r"\..+\.[A-Za-z0-9_]{8}\.(tmp|partial)")
_BACKUP = re.compile(r"\.(?P<target>.+)\.old-\d+")


def newest_run(root: Path = RUNS_ROOT) -> Path:
    """The most recently modified run under `root`."""
    runs = [p for p in Path(root).glob("*") if (p / "config.yaml").exists()]
    if not runs:
        raise UsageError(f"no runs under {root}/; pass --run or train one first")
    return max(runs, key=lambda p: (p / "config.yaml").stat().st_mtime)


def new_run_dir(name: str | None, data: Path, root: Path = RUNS_ROOT) -> Path:
    stem = name or f"{Path(data).stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    return Path(root) / stem


def save_run_config(run: Path, cfg: RunConfig) -> None:
    run.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run / "config.yaml", dump_yaml(to_dict(cfg)))


def discard_empty_run(run: Path) -> None:
    """Remove a run directory that holds nothing but its config.

    A command that created the run and failed before training wrote anything (bad data, a
    refused device) would otherwise leave it behind, and it would pass for the newest run.
    """
    entries = list(run.iterdir()) if run.is_dir() else []
    if sorted(e.name for e in entries if e.name != LOCK_FILE) in ([], ["config.yaml"]):
        shutil.rmtree(run)


def recover_interrupted_writes(folder: Path) -> None:
    """Undo what atomic writes cut off by a kill (SIGKILL, a power cut) left in `folder`.

    A target whose replacement was stopped between its two renames is restored from its
    backup (which is whole: the backup is the old target, renamed); a backup whose
    replacement landed, and every temporary file and folder, are removed. Only call it
    where nothing else is writing (the run's lock held)."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for entry in sorted(folder.iterdir()):
        if (backup := _BACKUP.fullmatch(entry.name)) is not None:
            target = folder / backup["target"]
            if target.exists() or target.is_symlink():
                _remove(entry)
            else:
                os.replace(entry, target)
        elif _TEMPORARY.fullmatch(entry.name):
            _remove(entry)


def recover_run(run: Path) -> None:
    """Tidy the folders a killed training of `run` wrote in (its checkpoint folders are
    the training loop's to tidy, when it starts)."""
    for folder in (Path(run), Path(run) / TOKENIZER, Path(run) / POLICY):
        recover_interrupted_writes(folder)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def load_run_config(run: Path) -> RunConfig:
    path = Path(run) / "config.yaml"
    if not path.exists():
        raise ArtifactError(f"{run}: not a run directory (no config.yaml)")
    cfg = from_dict(RunConfig, load_yaml(path))
    cfg.validate()
    return cfg


def locate_data(recorded: str | Path | None, run: Path) -> Path | None:
    """Where a run's recorded dataset is now: the path as recorded (relative to the folder
    training ran in), else, for a relative path, under the nearest folder above the run
    that holds it, so a run works from any folder; None when it is in neither place."""
    if not recorded:
        return None
    path = Path(recorded)
    if path.exists():
        return path
    if path.is_absolute():
        return None
    for folder in Path(run).resolve().parents:
        if (folder / path).exists():
            return folder / path
    return None


def update_run_manifest(run: Path, **fields: object) -> dict:
    """Rewrite the run manifest, keeping what earlier stages recorded."""
    previous = {}
    if (Path(run) / "manifest.json").exists():
        previous = read_manifest(run, "run", verify=False)
    keep = {
        k: v
        for k, v in previous.items()
        if k
        not in ("schema_version", "kind", "package_version", "created", "files", "content_hash")
    }
    return write_manifest(run, "run", {**keep, **fields, "name": Path(run).name})


def observed_demonstrations(cfg: RunConfig) -> Demonstrations:
    """The run's data as its policy observes it: with cameras, their frames and the state
    parts, recorded as the environment that serves camera observations."""
    import dataclasses

    from vqbet_cli.data.demonstrations import load_demonstrations
    from vqbet_cli.envs.registry import camera_env

    demos = load_demonstrations(cfg.data, cfg.observation)
    if cfg.observation.has_cameras:
        demos = dataclasses.replace(demos, env=camera_env(demos.env))
    return demos
