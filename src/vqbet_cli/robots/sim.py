"""`sim:<env>`: a registered environment driven as if it were a robot.

For rehearsal and tests of the control loop. Imperfections of real hardware can be
injected, each from the episode's own random stream so a rehearsal is reproducible:
- `obs_delay_steps`: observations arrive that many control steps late;
- `actuation_noise`: Gaussian noise (action units) added to what the actuators execute;
- `drop_rate`: the chance that a reading is lost and the previous one repeated (stale);
- `camera`: a frame of the scene at this size (pixels) with every reading, as a robot's
  camera would give (`frames["scene"]`, recorded as `camera_scene`);
- `camera_delay_steps`: for an environment observed through cameras, its camera parts
  arrive that many control steps later than its state parts (a camera's latency);
- `faults`: faults on a schedule (a driver that raises, stalls, dropped frames, NaN, a
  runstop, SIGTERM, a killed recorder), see `vqbet_cli.robots.faults`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from vqbet_cli.envs.registry import get_spec, make_env
from vqbet_cli.errors import UsageError
from vqbet_cli.evaluate.rollouts import Episode
from vqbet_cli.robots.faults import FaultSchedule, parse_faults
from vqbet_cli.robots.interface import STATE_KEY, Observation, Robot, RobotSpec, now
from vqbet_cli.robots.safety import RobotConfig, SafetyLimiter

SIM_OPTIONS = (
    "obs_delay_steps",
    "actuation_noise",
    "drop_rate",
    "camera",
    "camera_delay_steps",
    "faults",
)


class SimRobot(Robot):
    def __init__(self, env_name: str, config: RobotConfig) -> None:
        get_spec(env_name)  # unknown names fail here, with the list of known ones
        options = dict(config.driver)
        unknown = set(options) - set(SIM_OPTIONS)
        if unknown:
            raise UsageError(
                f"unknown sim options {sorted(unknown)} (known: {', '.join(SIM_OPTIONS)})"
            )
        self.delay = int(options.get("obs_delay_steps", 0))
        self.camera_delay = int(options.get("camera_delay_steps", 0))
        self.noise = float(options.get("actuation_noise", 0.0))
        self.drop_rate = float(options.get("drop_rate", 0.0))
        if min(self.delay, self.camera_delay) < 0 or self.noise < 0 or not 0 <= self.drop_rate < 1:
            raise UsageError("sim options: delays >= 0, noise >= 0, 0 <= drop_rate < 1")
        self.camera = int(options.get("camera", 0) or 0)
        if self.camera < 0:
            raise UsageError("sim option 'camera' is a frame size in pixels (> 0)")
        self.faults = FaultSchedule(parse_faults(options.get("faults", [])))
        self.env_name = env_name
        render = {"render_mode": "rgb_array", "render_size": self.camera} if self.camera else {}
        self.env: Any = make_env(env_name, **render)
        space = self.env.action_space
        self._low, self._high = space.low.astype(np.float64), space.high.astype(np.float64)
        limits = config.limits
        # The action space's bounds are the sim robot's joint limits unless the config says.
        if limits.low is None and np.isfinite(self._low).all():
            limits.low = self._low.tolist()
        if limits.high is None and np.isfinite(self._high).all():
            limits.high = self._high.tolist()
        # An environment observed as named parts (cameras, state) is a robot with those
        # parts; any other observes one flat state.
        spaces = getattr(self.env.observation_space, "spaces", None)
        self._camera_parts = tuple(
            name for name, space in (spaces or {}).items() if space.dtype == np.uint8
        )
        observation = (
            {name: tuple(space.shape) for name, space in spaces.items()}
            if spaces is not None
            else {STATE_KEY: tuple(self.env.observation_space.shape)}
        )
        self._spec = RobotSpec(
            name=f"sim:{env_name}",
            observation=observation,
            action_dim=int(space.shape[0]),
            env=env_name,
            cameras={"scene": (self.camera, self.camera, 3)} if self.camera else {},
        )
        super().__init__(SafetyLimiter(limits, self._spec.action_dim))
        self.outcome: Episode | None = None
        self.outcomes: list[Episode] = []
        self._done = True

    @property
    def spec(self) -> RobotSpec:
        return self._spec

    def _connect(self) -> None:
        return None

    def _disconnect(self) -> None:
        self.env.close()

    def begin_episode(self, seed: int, goal: Mapping[str, Any] | None = None) -> None:
        super().begin_episode(seed, goal)
        self._rng = np.random.default_rng([seed, 7])
        task = get_spec(self.env_name).goals
        options = task.reset_options(goal) if goal is not None and task is not None else None
        obs, info = self.env.reset(seed=seed, options=options)
        self._readings: deque[Any] = deque([_copied(obs)], maxlen=self.delay + 1)
        self._camera_readings: deque[Any] = deque(
            [_copied(obs)], maxlen=self.delay + self.camera_delay + 1
        )
        self._last: Observation | None = None
        self._done = False
        self.outcome = Episode(seed=seed)
        self.outcomes.append(self.outcome)

    def _read(self) -> Observation:
        poison = self.faults.before_reading()
        last = self._last
        if last is not None and (
            self.faults.drop_this_reading()
            or (self.drop_rate and self._rng.random() < self.drop_rate)
        ):
            return Observation(last.values, last.timestamp, frames=last.frames, stale=True)
        # The oldest reading kept is `delay` steps old (fewer at the start of an episode);
        # camera parts come from one `camera_delay` steps older still.
        reading = self._readings[0]
        if isinstance(reading, dict):
            older = self._camera_readings[0]
            values = {
                name: older[name] if name in self._camera_parts else value.astype(np.float32)
                for name, value in reading.items()
            }
        else:
            values = {STATE_KEY: np.asarray(reading, dtype=np.float32)}
        if poison:
            name = next(k for k in values if k not in self._camera_parts)
            values[name] = values[name].astype(np.float32, copy=True)
            values[name].reshape(-1)[0] = np.nan
        frames = {"scene": np.asarray(self.env.render())} if self.camera else {}
        self._last = Observation(values, now(), frames=frames)
        return self._last

    def runstopped(self) -> bool:
        return self.faults.runstop_engaged()

    def _send(self, action: np.ndarray) -> None:
        self.faults.before_send()
        executed = action
        if self.noise:
            executed = np.clip(
                action + self._rng.normal(0.0, self.noise, action.shape), self._low, self._high
            )
        obs, _, terminated, truncated, info = self.env.step(executed.astype(np.float32))
        self._readings.append(_copied(obs))
        self._camera_readings.append(_copied(obs))
        assert self.outcome is not None
        self.outcome.steps += 1
        self.outcome.record_info(info)
        self._done = bool(terminated or truncated)

    def _stop(self) -> None:
        # A simulated scene does not move between commands.
        return None

    def episode_done(self) -> bool:
        return self._done

    def episode_info(self) -> dict[str, Any]:
        return self.outcome.summary() if self.outcome is not None else {}


def _copied(obs: Any) -> Any:
    """An observation kept for later: a flat array, or named parts."""
    if isinstance(obs, dict):
        return {name: np.array(value) for name, value in obs.items()}
    return np.asarray(obs)
