from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vqbet_cli.errors import UsageError
from vqbet_cli.robots.safety import SafetyLimiter, SafetyLimits, load_robot_config


def test_max_step_caps_each_dimension_and_names_it() -> None:
    limiter = SafetyLimiter(SafetyLimits(max_step=[0.02, 0.1]), 2, ("dx", "dyaw"))
    out, hits = limiter.apply(np.array([0.05, -0.5]))
    np.testing.assert_allclose(out, [0.02, -0.1])
    assert hits == ["max_step:dx", "max_step:dyaw"]
    out, hits = limiter.apply(np.array([0.01, 0.05]))
    np.testing.assert_allclose(out, [0.01, 0.05])
    assert hits == []


def test_max_delta_caps_the_change_from_the_last_sent_command() -> None:
    limiter = SafetyLimiter(SafetyLimits(max_delta=5.0), 2)
    out, hits = limiter.apply(np.array([100.0, 100.0]))
    assert hits == []  # nothing sent yet: nothing to compare with
    limiter.commit(out)
    out, hits = limiter.apply(np.array([120.0, 98.0]))
    np.testing.assert_allclose(out, [105.0, 98.0])
    assert hits == ["max_delta:0"]
    limiter.reset()
    out, hits = limiter.apply(np.array([300.0, 0.0]))
    assert hits == []


def test_low_and_high_bound_absolute_targets() -> None:
    limiter = SafetyLimiter(SafetyLimits(low=[0.0, 0.0], high=[512.0, 512.0]), 2)
    out, hits = limiter.apply(np.array([-3.0, 600.0]))
    np.testing.assert_allclose(out, [0.0, 512.0])
    assert hits == ["low:0", "high:1"]


@pytest.mark.parametrize(
    "limits",
    [
        SafetyLimits(max_step=[0.1, 0.1, 0.1]),
        SafetyLimits(max_step=-1.0),
        SafetyLimits(low=1.0, high=0.0),
        SafetyLimits(max_delta=[float("nan"), 1.0]),
    ],
)
def test_bad_limits_are_refused(limits: SafetyLimits) -> None:
    with pytest.raises(UsageError):
        SafetyLimiter(limits, 2)


def test_robot_config_file(tmp_path: Path) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text("limits:\n  max_step: 0.02\ndriver:\n  obs_delay_steps: 2\n")
    cfg = load_robot_config(path)
    assert cfg.limits.max_step == 0.02
    assert cfg.driver == {"obs_delay_steps": 2}
    path.write_text("limits:\n  speed: 1\n")
    with pytest.raises(UsageError, match="unknown limits"):
        load_robot_config(path)
    path.write_text("motors: {}\n")
    with pytest.raises(UsageError, match="unknown sections"):
        load_robot_config(path)
