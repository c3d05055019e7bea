"""Driving through an unsignalised four-way intersection, after highway-env's intersection
task: the ego car comes from the south and is told to turn left, go straight or turn right,
among traffic driven by highway-env's IDM vehicles, which yield by the road's priorities.

The simulator is highway-env's (`pip install highway-env`): its road network, vehicles,
collisions and traffic. This environment steps it at PLAN_DT (2 Hz, 8 frames of 1/16 s),
observes it as typed tokens (tokens.py) and takes a plan as its action: the next six
waypoints (x, y) in the ego frame, 0.5 s apart. A tracking controller (pure pursuit for the
steering, a position error for the acceleration) drives the ego along the plan until the
next one, as a planner's plans are executed on a car.

An episode ends when the ego crashes, leaves the road (LANE_MARGIN metres from every lane),
reaches an exit (the one of its mission: success; another: failure) or after `max_steps`
steps (MAX_STEPS, 20 s). reset(seed=S) draws the mission from np.random.default_rng(S)
and the traffic from highway-env's own generator seeded with S; reset(options={"mission":
"left"}) commands the mission.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np

from vqbet_cli.envs.driving import tokens
from vqbet_cli.envs.driving.geometry import CAR_LENGTH, CAR_WIDTH, boxes_overlap, path_headings
from vqbet_cli.envs.driving.tokens import MISSIONS, PLAN_DT, PLAN_STEPS
from vqbet_cli.envs.options import checked_action, checked_render_mode

SIM_HZ = 16  # frames per second of the simulation: 8 per plan step
FRAMES = int(SIM_HZ * PLAN_DT)
MAX_STEPS = 60
SENSOR_RANGE = 50.0  # metres: vehicles farther than this give no token
LANE_MARGIN = 6.0  # metres from the nearest lane's centre line: off the road
STOP_GAP = 1.0  # metres short of the approach lane's end where the expert waits
YIELD_HORIZON = 4.0  # seconds of predicted paths the expert checks before entering
YIELD_MARGIN = 1.0  # metres added to both cars' length and width in that check
TIME_GAP = 0.7  # seconds either side of the same moment that still count
START_ACCELERATION = 3.0  # m/s^2 the expert assumes it would enter with
PATH_AHEAD = 30.0  # metres of its path the expert watches for a car in front
PATH_WIDTH = 2.5  # metres from the path's centre line where a car is in the way
IDM_ACC, IDM_BRAKE = 3.0, 3.0  # the expert's comfortable acceleration and braking, m/s^2
IDM_MIN_GAP, IDM_TIME_GAP = 3.0, 1.5  # metres and seconds
LOOKAHEAD_S = 0.5  # pure pursuit aims at the plan's point this far ahead in time
ACC_MAX = 6.0  # m/s^2, the IDM vehicles' own limit in this scene
START_LANE = ("o0", "ir0", 0)
# The exit each mission leaves by, seen from the southern approach (highway-env's nodes).
EXITS = {"left": "o1", "straight": "o2", "right": "o3"}
EXIT_MISSION = {node: mission for mission, node in EXITS.items()}
HIGHWAY_CONFIG = {
    "simulation_frequency": SIM_HZ,
    "policy_frequency": int(1 / PLAN_DT),
    "duration": MAX_STEPS * PLAN_DT,
    "action": {"type": "ContinuousAction"},  # the ego is replaced by a PlanFollower
    "observation": {"type": "Kinematics"},
}


def _plan_follower_class() -> type:
    """highway-env's IDM vehicle, driven by a plan when it has one (`PlanFollower.plan`):
    its IDM and the road's yielding rule still run, and the expert reads them."""
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

    class PlanFollower(IDMVehicle):
        plan: np.ndarray | None = None  # world points (PLAN_STEPS + 1, 2) at 0, 0.5, .. 3 s
        plan_clock = 0.0  # seconds since the plan was given

        def act(self, action: Any = None) -> None:
            if self.plan is None:
                super().act(action)
                return
            if self.crashed:
                return
            Vehicle.act(self, self.tracking_action())

        def tracking_action(self) -> dict[str, float]:
            times = PLAN_DT * np.arange(PLAN_STEPS + 1)
            ahead = _interpolate(self.plan, times, self.plan_clock + LOOKAHEAD_S)
            local = tokens.to_ego(ahead, self.position, self.heading)
            squared = float(local @ local)
            steering = 0.0
            if squared > 0.25:
                curvature = 2.0 * local[1] / squared
                beta = math.asin(max(-1.0, min(1.0, curvature * self.LENGTH / 2)))
                steering = math.atan(2.0 * math.tan(beta))
            steering = max(-self.MAX_STEERING_ANGLE, min(self.MAX_STEERING_ANGLE, steering))
            # The acceleration that puts the car on the plan's point half a step ahead.
            horizon = PLAN_DT
            target = _interpolate(self.plan, times, self.plan_clock + horizon)
            along = float(tokens.to_ego(target, self.position, self.heading)[0])
            acceleration = 2.0 * (along - self.speed * horizon) / horizon**2
            acceleration = max(-ACC_MAX, min(ACC_MAX, acceleration))
            acceleration = max(acceleration, -self.speed * SIM_HZ)  # never reverse
            return {"steering": steering, "acceleration": acceleration}

        def step(self, dt: float) -> None:
            super().step(dt)
            self.plan_clock += dt

    return PlanFollower


def _interpolate(points: np.ndarray, times: np.ndarray, t: float) -> np.ndarray:
    """The point of a polyline timed at `times` at time t (held at its ends)."""
    return np.array([np.interp(t, times, points[:, 0]), np.interp(t, times, points[:, 1])])


class DrivingEnv(gym.Env):
    """The intersection with token observations and plan actions (module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(1 / PLAN_DT)}

    def __init__(
        self,
        render_mode: str | None = None,
        max_steps: int = MAX_STEPS,
        traffic: float = 0.4,  # new cars tried per second (highway-env's: 0.6)
        vehicles: int = 10,
    ) -> None:
        from highway_env.envs.intersection_env import IntersectionEnv

        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, not {max_steps}")
        if not 0.0 <= traffic <= 1.0:
            raise ValueError(f"traffic (the spawn probability) must be in [0, 1], not {traffic}")
        self.render_mode = checked_render_mode(render_mode)
        self.max_steps = int(max_steps)
        config = {
            **HIGHWAY_CONFIG,
            "duration": self.max_steps * PLAN_DT,
            "spawn_probability": float(traffic),
            "initial_vehicle_count": int(vehicles),
        }
        self.highway = IntersectionEnv(config=config, render_mode=self.render_mode)
        self.follower_class = _plan_follower_class()
        high = np.full(tokens.OBS_DIM, np.inf, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        high = np.full(tokens.ACTION_DIM, 100.0, dtype=np.float32)
        self.action_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self.mission = 0
        self.ego: Any = None
        self._steps = 0
        self._past: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=tokens.HISTORY_STEPS)
        self._last = (0.0, 0.0)  # heading and speed a step ago
        self._end: str | None = None
        self._route_lanes: set[tuple[str, str]] = set()

    @property
    def road(self) -> Any:
        return self.highway.road

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng = np.random.default_rng(seed) if seed is not None else self.np_random
        if options and "mission" in options:
            self.mission = commanded_mission(options["mission"])
        else:
            self.mission = int(rng.integers(len(MISSIONS)))
        self.highway.configure({"destination": EXITS[MISSIONS[self.mission]]})
        self.highway.reset(seed=seed)
        self._replace_ego()
        self._steps = 0
        self._end = None
        self._past.clear()
        self._last = (float(self.ego.heading), float(self.ego.speed))
        return self._observation(), self._info()

    def _replace_ego(self) -> None:
        """The scene's ego (highway-env's controlled vehicle) as a PlanFollower in the same
        state, routed to the mission's exit."""
        old = self.highway.controlled_vehicles[0]
        ego = self.follower_class(self.road, old.position.copy(), old.heading, old.speed)
        ego.plan_route_to(EXITS[MISSIONS[self.mission]])
        # The route's lanes (highway-env drops them from `route` as the car goes on).
        self._route_lanes = {tuple(index[:2]) for index in ego.route}
        vehicles = self.road.vehicles
        vehicles[vehicles.index(old)] = ego
        self.highway.controlled_vehicles = [ego]
        self.ego = ego

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        what = (
            f"a driving action is a plan of {tokens.ACTION_DIM} finite numbers: {PLAN_STEPS}"
            " waypoints (x, y) in metres in the ego frame"
        )
        plan = tokens.plan_points(checked_action(action, tokens.ACTION_DIM, what))
        ego = self.ego
        self._past.appendleft((ego.position.copy(), ego.velocity.copy()))
        self._last = (float(ego.heading), float(ego.speed))
        world = tokens.to_world(plan, ego.position, ego.heading)
        ego.plan = np.vstack([ego.position, world])
        ego.plan_clock = 0.0
        for _ in range(FRAMES):
            self.road.act()
            self.road.step(1.0 / SIM_HZ)
        self.highway.steps += FRAMES
        self.highway.time += PLAN_DT
        self._steps += 1
        self.highway._clear_vehicles()
        # Other cars that crash into each other leave the road (towed at once): a wreck
        # would block the junction for good, and the task is the ego's driving.
        others_crashed = [v for v in self.road.vehicles if v.crashed and v is not ego]
        for vehicle in others_crashed:
            self.road.vehicles.remove(vehicle)
        # highway-env tries one new car per second at its 1 Hz; here one per step at 2 Hz.
        spawn = self.highway.config["spawn_probability"] * PLAN_DT
        self.highway._spawn_vehicle(spawn_probability=spawn)
        self._end = self._ending()
        terminated = self._end is not None
        truncated = not terminated and self._steps >= self.max_steps
        info = self._info()
        return self._observation(), float(info["is_success"]), terminated, truncated, info

    def _ending(self) -> str | None:
        """Why the episode ends now: "crash", "off_road", "exit:<mission>", or None."""
        ego = self.ego
        if ego.crashed:
            return "crash"
        lane = self.road.network.get_lane(ego.lane_index)
        if lane.distance(ego.position) > LANE_MARGIN:
            return "off_road"
        if self.highway.has_arrived(ego):
            return "exit:" + EXIT_MISSION.get(ego.lane_index[1], "unknown")
        return None

    def exit_taken(self) -> str | None:
        """The mission whose exit the ego left by, or None."""
        if self._end and self._end.startswith("exit:"):
            return self._end.removeprefix("exit:")
        return None

    def _info(self) -> dict[str, Any]:
        taken = self.exit_taken()
        success = taken == MISSIONS[self.mission]
        return {
            "mission": MISSIONS[self.mission],
            "is_success": success,
            "crashed": bool(self.ego.crashed),
            "off_road": self._end == "off_road",
            "exit": taken,
            "mission_index": self.mission,
            "mode": MISSIONS.index(taken) if taken in MISSIONS else -1,  # the exit taken
            "time_s": self._steps * PLAN_DT,
            "ego_pose": [
                float(self.ego.position[0]),
                float(self.ego.position[1]),
                float(self.ego.heading),
            ],
        }

    def _observation(self) -> np.ndarray:
        ego = self.ego
        heading, speed = float(ego.heading), float(ego.speed)
        last_heading, last_speed = self._last
        yaw_rate = _wrap(heading - last_heading) / PLAN_DT if self._steps else 0.0
        acceleration = (speed - last_speed) / PLAN_DT if self._steps else 0.0
        steering = float(ego.action.get("steering", 0.0)) if ego.action else 0.0
        state = [speed, yaw_rate, acceleration, _wrap(heading), steering]
        return tokens.observation(
            self.mission, state, self._history(), self.objects(), location=ego.position
        )

    def _history(self) -> np.ndarray:
        """(HISTORY_STEPS, 4): the ego's past positions and velocities in today's frame;
        before the episode's start, the car is taken to have driven at constant velocity."""
        ego = self.ego
        rows = []
        for k in range(1, tokens.HISTORY_STEPS + 1):
            if k <= len(self._past):
                position, velocity = self._past[k - 1]
            else:
                position = ego.position - ego.velocity * PLAN_DT * k
                velocity = ego.velocity
            local = tokens.to_ego(position, ego.position, ego.heading)
            rows.append([*local, *(tokens.rotation(ego.heading) @ velocity)])
        return np.asarray(rows)

    def objects(self) -> np.ndarray:
        """The other vehicles' tokens (K, OBJECT_WIDTH), nearest first, within SENSOR_RANGE."""
        ego = self.ego
        seen = []
        for vehicle in self.road.vehicles:
            if vehicle is ego:
                continue
            distance = float(np.linalg.norm(vehicle.position - ego.position))
            if distance <= SENSOR_RANGE:
                seen.append((distance, vehicle))
        seen.sort(key=lambda item: item[0])
        rows = []
        for _, vehicle in seen[: tokens.MAX_OBJECTS]:
            position = tokens.to_ego(vehicle.position, ego.position, ego.heading)
            velocity = tokens.rotation(ego.heading) @ vehicle.velocity
            rows.append(tokens.object_token(position, velocity))
        return np.asarray(rows).reshape(-1, tokens.OBJECT_WIDTH)

    def agent_boxes(self) -> np.ndarray:
        """Every other vehicle's box now, (K, 5): x, y, heading, length, width (world)."""
        return np.asarray(
            [
                [*v.position, v.heading, v.LENGTH, v.WIDTH]
                for v in self.road.vehicles
                if v is not self.ego
            ]
        ).reshape(-1, 5)

    def expert_plan(self, acceleration_noise: float = 0.0) -> np.ndarray:
        """The plan (ACTION_DIM,) a careful driver makes now: the ego's route to its exit,
        at the speeds its IDM acceleration gives for the next 3 s (it brakes for the car
        ahead), stopping at the stop line instead while entering would cross another
        car's path (`must_yield`); `acceleration_noise` (m/s^2) is added to the
        acceleration."""
        from highway_env.vehicle.behavior import IDMVehicle

        ego = self.ego
        ego.follow_road()
        ego.target_speed = float(ego.lane.speed_limit or 10.0)
        front, rear = self.road.neighbour_vehicles(ego, ego.lane_index)
        acceleration = float(IDMVehicle.acceleration(ego, ego, front, rear))
        ahead = self._car_ahead_on_path()
        if ahead is not None:
            acceleration = min(acceleration, _idm(float(ego.speed), ego.target_speed, *ahead))
        to_stop = self._distance_to_stop_line()
        if to_stop is not None and self.must_yield(ahead):
            acceleration = min(acceleration, _stop_acceleration(float(ego.speed), to_stop))
        acceleration = max(-ACC_MAX, min(ACC_MAX, acceleration + acceleration_noise))
        distances = _distances(float(ego.speed), acceleration, ego.target_speed)
        world = np.asarray([_route_point(ego, self.road.network, d) for d in distances])
        return tokens.to_ego(world, ego.position, ego.heading).ravel().astype(np.float32)

    def _car_ahead_on_path(self) -> tuple[float, float] | None:
        """(gap in metres, speed along the path) of the nearest car on the ego's path in
        the next PATH_AHEAD metres, whatever lane it is on: where the intersection's lanes
        overlap, a car on another lane can be the car in front."""
        ego, network = self.ego, self.road.network
        distances = np.arange(1.0, PATH_AHEAD + 1e-9, 1.0)
        path = np.asarray([_route_point(ego, network, d) for d in distances])
        nearest: tuple[float, float] | None = None
        for vehicle in self.road.vehicles:
            if vehicle is ego:
                continue
            offsets = np.linalg.norm(path - vehicle.position, axis=1)
            i = int(np.argmin(offsets))
            if offsets[i] > PATH_WIDTH:
                continue
            gap = float(distances[i]) - vehicle.LENGTH
            step = path[min(i + 1, len(path) - 1)] - path[max(i - 1, 0)]
            along = float(vehicle.velocity @ step / max(np.linalg.norm(step), 1e-6))
            if nearest is None or gap < nearest[0]:
                nearest = (gap, along)
        return nearest

    def _distance_to_stop_line(self) -> float | None:
        """Metres to the end of the approach lane, or None once the ego has entered."""
        ego = self.ego
        if tuple(ego.lane_index[:2]) != START_LANE[:2]:
            return None
        left = ego.lane.length - ego.lane.local_coordinates(ego.position)[0] - STOP_GAP
        return None if left < 0.0 else float(left)

    def must_yield(self, ahead: tuple[float, float] | None = None) -> bool:
        """Whether entering now would bring the ego's box, grown by YIELD_MARGIN, onto
        another car's: the ego predicted along its route from its speed (speeding up at
        START_ACCELERATION to the lane's limit, or to the speed of a car ahead on its path),
        every other car along its own route (a waiting one as if it set off, a moving one at
        its speed), over YIELD_HORIZON seconds with TIME_GAP seconds of slack either way.
        Cars on the ego's own lanes are the IDM's to follow. `ahead`: the car ahead on the
        path (`_car_ahead_on_path`), when the caller has it already."""
        ego, network = self.ego, self.road.network
        times = np.arange(0.0, YIELD_HORIZON + 1e-9, 0.1)
        limit = float(ego.lane.speed_limit or 10.0)
        if ahead is None:
            ahead = self._car_ahead_on_path()
        if ahead is not None and ahead[0] < PATH_AHEAD:  # no faster than the car in front
            my_limit = min(limit, max(ahead[1], START_ACCELERATION))
        else:
            my_limit = limit
        mine = np.asarray(
            [_route_point(ego, network, d) for d in _travel(float(ego.speed), times, my_limit)]
        )
        my_headings = path_headings(mine, float(ego.heading))
        own_lanes = self._route_lanes
        near = np.abs(times[:, None] - times[None, :]) <= TIME_GAP
        for vehicle in self.road.vehicles:
            if vehicle is ego or tuple(vehicle.lane_index[:2]) in own_lanes:
                continue
            if np.linalg.norm(vehicle.position - ego.position) > SENSOR_RANGE:
                continue
            # A waiting car may set off: a car at a standstill is taken to speed up to the
            # limit; a moving one to keep its speed.
            if vehicle.speed < 1.0:
                travelled = _travel(vehicle.speed, times, limit)
            else:
                travelled = vehicle.speed * times
            theirs = np.asarray([_route_point(vehicle, network, d) for d in travelled])
            gaps = np.linalg.norm(mine[:, None, :] - theirs[None, :, :], axis=-1)
            i, j = np.nonzero(near & (gaps < CAR_LENGTH + YIELD_MARGIN))
            if not len(i):
                continue
            their_headings = path_headings(theirs, float(vehicle.heading))
            inflated = (CAR_LENGTH + YIELD_MARGIN, CAR_WIDTH + YIELD_MARGIN)
            if boxes_overlap(
                mine[i], my_headings[i], theirs[j], their_headings[j], *inflated
            ).any():
                return True
        return False

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.highway.render()

    def close(self) -> None:
        self.highway.close()


def commanded_mission(value: Any) -> int:
    """A commanded mission (its name or index) as its index; a ValueError otherwise."""
    if isinstance(value, str):
        return tokens.mission_index(value)
    integer = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if integer and 0 <= int(value) < len(MISSIONS):
        return int(value)
    raise ValueError(f"a mission is one of {', '.join(MISSIONS)} (or its index 0..2)")


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _route_point(vehicle: Any, network: Any, distance: float) -> np.ndarray:
    """The point `distance` metres further along a vehicle's route (its lanes' centres;
    a vehicle without a route goes on along its lane). highway-env drops lanes from a
    route once passed, so the chain is the present lane, then the route's lanes after it."""
    here = vehicle.lane_index
    route = list(vehicle.route or [])
    ends = [tuple(index[:2]) for index in route]
    chain = route[ends.index(tuple(here[:2])) :] if tuple(here[:2]) in ends else [here, *route]
    lane = network.get_lane(chain[0])
    s = lane.local_coordinates(vehicle.position)[0] + distance
    i = 0
    while s > lane.length and i + 1 < len(chain):
        s -= lane.length
        i += 1
        lane = network.get_lane(chain[i])
    return np.asarray(lane.position(s, 0.0), dtype=np.float64)


def _distances(speed: float, acceleration: float, limit: float) -> list[float]:
    """Distance travelled at each waypoint's time under a constant acceleration, the speed
    kept within [0, limit]."""
    travelled, distances, substeps = 0.0, [], 10
    for _ in range(PLAN_STEPS):
        for _ in range(substeps):
            speed = max(0.0, min(limit, speed + acceleration * PLAN_DT / substeps))
            travelled += speed * PLAN_DT / substeps
        distances.append(travelled)
    return distances


def _stop_acceleration(speed: float, distance: float) -> float:
    """The constant acceleration that stops a car at `distance` metres (full braking when
    it is already there)."""
    if distance < 0.5:
        return -ACC_MAX
    return -(speed**2) / (2.0 * distance)


def _travel(speed: float, times: np.ndarray, limit: float) -> np.ndarray:
    """Distance covered by each of `times` by a car that speeds up from `speed` at
    START_ACCELERATION to `limit` (times evenly spaced from 0)."""
    dt = float(times[1] - times[0])
    speeds = np.minimum(max(limit, speed), max(speed, 0.0) + START_ACCELERATION * times)
    return np.concatenate([[0.0], np.cumsum(speeds[1:] * dt)])


def _idm(speed: float, wanted: float, gap: float, front_speed: float) -> float:
    """The intelligent driver model's acceleration behind a car `gap` metres ahead
    (bumper to bumper) that moves at `front_speed` along the path."""
    desired = IDM_MIN_GAP + speed * IDM_TIME_GAP
    desired += speed * (speed - front_speed) / (2.0 * math.sqrt(IDM_ACC * IDM_BRAKE))
    free = 1.0 - (speed / max(wanted, 0.1)) ** 4
    return IDM_ACC * (free - (max(desired, 0.0) / max(gap, 0.1)) ** 2)
