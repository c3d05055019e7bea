"""Robots by name: `stretch`, or `sim:<env>` for any registered environment."""

from __future__ import annotations

from pathlib import Path

from vqbet_cli.envs.registry import env_names
from vqbet_cli.errors import UnknownNameError
from vqbet_cli.robots.interface import Robot
from vqbet_cli.robots.safety import RobotConfig, load_robot_config

CONFIG_DIR = Path(__file__).parent / "configs"
SIM_PREFIX = "sim:"


def robot_names() -> list[str]:
    return ["stretch", *(SIM_PREFIX + env for env in env_names())]


def is_simulated(name: str) -> bool:
    return name.startswith(SIM_PREFIX)


def default_config(name: str) -> Path | None:
    """The config shipped for a robot (hardware has one; simulated robots need none)."""
    path = CONFIG_DIR / f"{name}.yaml"
    return path if path.is_file() else None


def make_robot(name: str, config_path: Path | None = None) -> Robot:
    """An unconnected robot; its config from `config_path`, else the one shipped for it."""
    if is_simulated(name):
        from vqbet_cli.robots.sim import SimRobot

        env = name[len(SIM_PREFIX) :]
        if env not in env_names():
            raise UnknownNameError("robot", name, robot_names())
        return SimRobot(env, _config(name, config_path))
    if name == "stretch":
        from vqbet_cli.robots.stretch import StretchRobot

        return StretchRobot(_config(name, config_path))
    raise UnknownNameError("robot", name, robot_names())


def _config(name: str, path: Path | None) -> RobotConfig:
    return load_robot_config(path if path is not None else default_config(name))
