"""`sim:<env>`: a registered environment driven as if it were a robot.

For rehearsal and tests of the control loop. Imperfections of real hardware can be
injected, each from the episode's own random stream so a rehearsal is reproducible:
- `obs_delay_steps`: observations arrive that many control steps late;
- `actuation_noise`: Gaussian noise (action units) added to what the actuators execute;
- `drop_rate`: the chance that a reading is lost and the previous one repeated (stale);
- `camera`: a frame of the scene at this size (pixels) with every reading, as a robot's
  camera would give (`frames["scene"]`, recorded as `camera_scene`);
- `faults`: faults on a schedule (a driver that raises, stalls, dropped frames, NaN, a
  runstop, SIGTERM, a killed recorder), see `vqbet_cli.robots.faults`.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from vqbet_cli.envs.registry import get_spec, make_env
from vqbet_cli.errors import UsageError
from vqbet_cli.evaluate.rollouts import Episode
from vqbet_cli.robots.faults import FaultSchedule, parse_faults
from vqbet_cli.robots.interface import STATE_KEY, Observation, Robot, RobotSpec, now
from vqbet_cli.robots.safety import RobotConfig, SafetyLimiter

SIM_OPTIONS = ("obs_delay_steps", "actuation_noise", "drop_rate", "camera", "faults")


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
        self.noise = float(options.get("actuation_noise", 0.0))
        self.drop_rate = float(options.get("drop_rate", 0.0))
        if self.delay < 0 or self.noise < 0 or not 0 <= self.drop_rate < 1:
            raise UsageError("sim options: delay >= 0, noise >= 0, 0 <= drop_rate < 1")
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
        self._spec = RobotSpec(
            name=f"sim:{env_name}",
            observation={STATE_KEY: tuple(self.env.observation_space.shape)},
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

    def begin_episode(self, seed: int) -> None:
        super().begin_episode(seed)
        self._rng = np.random.default_rng([seed, 7])
        obs, info = self.env.reset(seed=seed)
        self._readings: deque[np.ndarray] = deque([np.asarray(obs)], maxlen=self.delay + 1)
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
        # The oldest reading kept is `delay` steps old (fewer at the start of an episode).
        state = np.asarray(self._readings[0], dtype=np.float32)
        if poison:
            state = state.copy()
            state[0] = np.nan
        frames = {"scene": np.asarray(self.env.render())} if self.camera else {}
        self._last = Observation({STATE_KEY: state}, now(), frames=frames)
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
        self._readings.append(np.asarray(obs))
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
