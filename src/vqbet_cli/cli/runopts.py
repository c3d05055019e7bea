"""Turning command-line options into a run: which run, its config, its overrides."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vqbet_cli.cli.common import err


def resolve_run(run: Path | None, must_exist: bool = True) -> Path:
    """The run named, or the newest under ./runs (saying which)."""
    from vqbet_cli.artifacts.runs import newest_run
    from vqbet_cli.errors import UsageError

    if run is not None:
        if must_exist and not (run / "config.yaml").exists():
            raise UsageError(f"{run}: not a run directory (no config.yaml)")
        return run
    chosen = newest_run()
    err.print(f"using the newest run: {chosen}", highlight=False)
    return chosen


def build_config(
    run: Path, data: Path | None, config: Path | None, overrides: dict[str, dict[str, Any]]
) -> Any:
    """The run's config (or defaults), then a YAML file, then command-line overrides."""
    from vqbet_cli.artifacts.runs import load_run_config, locate_data
    from vqbet_cli.config import RunConfig, from_dict, load_yaml, to_dict
    from vqbet_cli.errors import UsageError

    cfg = load_run_config(run) if (run / "config.yaml").exists() else RunConfig()
    merged = to_dict(cfg)
    if config is not None:
        for section, values in load_yaml(config).items():
            if isinstance(values, dict) and isinstance(merged.get(section), dict):
                merged[section].update(values)
            else:
                merged[section] = values
    for section, values in overrides.items():
        merged[section].update({k: v for k, v in values.items() if v is not None})
    if data is not None:
        merged["data"] = str(data)
    elif (located := locate_data(merged.get("data"), run)) is not None:
        # A recorded path is relative to the folder the run trained in; from elsewhere,
        # find it the way eval and ablate do.
        merged["data"] = str(located)
    cfg = from_dict(RunConfig, merged)
    if not cfg.data:
        raise UsageError("no dataset: pass --data")
    cfg.validate()
    return cfg
