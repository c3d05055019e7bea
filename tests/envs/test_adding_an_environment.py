"""The worked example of docs/adding-an-environment.md: a new environment is one package
plus one registry line, and every command takes it from there."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


@pytest.fixture
def reach(monkeypatch: pytest.MonkeyPatch):
    """docs/examples/reach, registered as its one registry line would register it."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    import reach as package

    from vqbet_cli.envs import registry

    monkeypatch.setitem(registry.ENVS, package.SPEC.name, package.SPEC)
    yield package
    for name in [m for m in sys.modules if m == "reach" or m.startswith("reach.")]:
        del sys.modules[name]


def test_the_example_package_is_self_contained(reach) -> None:
    # Everything the tool asks of the environment comes from inside its own folder.
    folder = EXAMPLES / "reach"
    spec = reach.SPEC
    for part in (spec.expert, spec.metrics, spec.outcome, spec.data_outcome, spec.scene.draw):
        assert Path(sys.modules[part.__module__].__file__).parent == folder
    assert Path(sys.modules[spec.env_class().__module__].__file__).parent == folder


def test_collect_train_and_evaluate_the_new_environment(
    reach, cli, tiny_config: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = cli(
        "data", "collect", "--env", "reach", "--episodes", "24", "--noise", "0.005",
        "--out", "reach.zarr",
    )  # fmt: skip
    assert result.code == 0, result.stderr
    assert cli("data", "validate", "reach.zarr").code == 0

    result = cli(
        "train", "--stage", "all", "--data", "reach.zarr", "--run", "run",
        "--config", str(tiny_config), "--device", "cpu",
    )  # fmt: skip
    assert result.code == 0, result.stderr

    result = cli("eval", "--run", "run", "--episodes", "4", "--seed", "100", "--json")
    assert result.code == 0, result.stderr
    shown = json.loads(result.stdout)
    # The environment's own metrics and the data's outcome labels, from its package.
    assert sum(shown["goal_counts"]) <= 4 and "goal_entropy_bits" in shown
    assert set(shown["data_outcomes"]) == {"left", "right"}
    assert sum(shown["data_outcomes"].values()) == 24
    (folder,) = [p for p in (tmp_path / "run" / "eval").iterdir() if p.is_dir()]
    assert {p.name for p in folder.iterdir()} >= {
        "metrics.json",
        "report.md",
        "trajectories.png",
        "data_vs_policy.png",
        "scores.png",
    }
