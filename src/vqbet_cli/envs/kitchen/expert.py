"""The scripted Franka Kitchen expert: four of the seven tasks, in a random order.

It reads the simulation (privileged state) and drives the end effector with damped least
squares on the `end_effector` site's Jacobian: a Cartesian step towards a waypoint (and an
orientation error towards a target rotation) becomes 7 joint displacements, then the
environment's normalised joint-velocity action. Each task is a short script of waypoints
relative to the model's own sites and joint anchors:

- light switch, slide cabinet: line up beside the handle and push it sideways;
- microwave, hinge cabinet: grasp the handle and follow the door's arc about its hinge,
  turning the gripper part of the way with it;
- bottom and top burner: grasp the knob and turn the wrist about the knob's axis;
- kettle: grasp the handle with the fingers turned vertical, lift and carry it back onto the
  top-left burner, release.

Between tasks the hand backs off and the arm returns to its home posture in joint space, so
every task starts from the same configuration; every script ends as soon as its task is
done. Four tasks take 250-495 steps (the kitchen's default limit is 500). With `noise`,
Gaussian noise of that scale is added to every action (the noise-free one is
`clean_action`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from vqbet_cli.envs.kitchen.env import ORDERS, TASKS, KitchenEnv, task_definitions

# Controller: metres per step, the joint-velocity gain, DLS damping. The environment's
# position servos lag the joint step an action asks for, so a gain above 1 is needed to keep
# pace; 3 did too, but made the arm overshoot and its commands flip sign from step to step
# (a mean action change of 0.235 per joint per step over 200 episodes, against 0.112 now;
# benchmarks/experts/kitchen_expert.py), which a policy cannot tell from noise. Below 1.5 the hand
# is too slow for the scripts' step budgets.
MAX_SPEED = 0.05
ACTION_GAIN = 1.5
# Pulling a door open needs the stiffer gain: at 1.5 the hand stalls against the door's
# resistance part of the way round.
ARC_GAIN = 3.0
DAMPING = 0.05
BIAS_RANGE, BIAS_GAIN, BIAS_LIMIT = 0.05, 0.3, 0.04
MAX_TURN = 0.1  # radians per step
ROTATION_TOL = 0.15  # radians: a waypoint is reached once the hand is this well aligned
ARC_HOLD = 3  # steps per increment of a door's angle
# The environment turns action a into a joint step of a * 2 rad/s * 0.08 s.
JOINT_STEP_PER_ACTION = 0.16
OPEN, CLOSED = 0.04, 0.0
RETREAT_Y = 0.38  # the hand backs off to this depth (world y) between tasks
GRASP_STEPS = 8  # the fingers need this long to close on a handle
MICROWAVE_STEP = 0.03  # radians of door angle per ARC_HOLD steps
HINGE_DZ, HINGE_SHRINK, HINGE_TURN, HINGE_STEP, HINGE_END = -0.1, 0.85, 0.3, 0.07, 1.7
# The return to the home posture; a gain of 1 overshot there as well.
HOME_STEPS, HOME_TOL, HOME_GAIN = 25, 0.03, 0.5
# Scripts push a little past "done" so that a task stays done when the hand lets go.
MARGIN = 0.08


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """The small rotation (axis times angle) that takes `current` to `target`."""
    e = target @ current.T
    return 0.5 * np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]])


def task_distance(data: Any, task: str) -> float:
    """How far a task's joints are from its goal, as gymnasium-robotics measures it."""
    indices, goals, _ = task_definitions()
    return float(np.linalg.norm(data.qpos[indices[task]] - goals[task]))


class ArmController:
    """Cartesian waypoints to the kitchen's joint-velocity actions."""

    def __init__(self, env: KitchenEnv) -> None:
        import mujoco

        self._mujoco = mujoco
        self.model, self.data = env.model, env.data
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self.home_rotation = self.rotation()
        self._jp = np.zeros((3, self.model.nv))
        self._jr = np.zeros((3, self.model.nv))
        self._bias = np.zeros(3)

    def new_waypoint(self) -> None:
        self._bias = np.zeros(3)

    def position(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()

    def rotation(self) -> np.ndarray:
        return self.data.site_xmat[self.site].reshape(3, 3).copy()

    def action(
        self,
        target: np.ndarray,
        grip: float,
        rotation: np.ndarray | None = None,
        integrate: bool = False,
        gain: float | None = None,
    ) -> np.ndarray:
        rotation = self.home_rotation if rotation is None else rotation
        self._mujoco.mj_jacSite(self.model, self.data, self._jp, self._jr, self.site)
        jac = np.vstack([self._jp[:, :7], self._jr[:, :7]])
        error = np.asarray(target) - self.position()
        # Integral action near the waypoint: the position servos sag under gravity and
        # contact, and the bias it learns cancels that steady-state error.
        if integrate and np.linalg.norm(error) < BIAS_RANGE:
            self._bias = np.clip(self._bias + BIAS_GAIN * error, -BIAS_LIMIT, BIAS_LIMIT)
        move = error + self._bias
        dist = float(np.linalg.norm(move))
        if dist > MAX_SPEED:
            move *= MAX_SPEED / dist
        turn = np.clip(rotation_error(rotation, self.rotation()), -MAX_TURN, MAX_TURN)
        twist = np.concatenate([move, turn])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + DAMPING**2 * np.eye(6), twist)
        action = np.zeros(9)
        action[:7] = (ACTION_GAIN if gain is None else gain) * dq / JOINT_STEP_PER_ACTION
        action[7:9] = (grip - self.data.qpos[7:9]) / JOINT_STEP_PER_ACTION
        return np.clip(action, -1.0, 1.0)


Script = Iterator[np.ndarray]


class KitchenExpert:
    """Completes `tasks` (names, in order) in a KitchenEnv; one action per `act` call."""

    def __init__(
        self, env: KitchenEnv, tasks: list[str], rng: np.random.Generator, noise: float = 0.0
    ) -> None:
        self.env = env
        self.tasks = list(tasks)
        self.rng = rng
        self.noise = noise
        self.mode = ORDERS.index(tuple(TASKS.index(t) for t in tasks))
        self.clean_action = np.zeros(9)
        self._script: Script | None = None

    def reset(self, obs: np.ndarray) -> None:
        self.arm = ArmController(self.env)
        self.home_qpos = self.env.data.qpos[:7].copy()
        self._script = self._episode(self.tasks)

    def take_over(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        """Finish an episode someone else began since `reset` (`vqbet data collect
        --takeover`): the tasks already completed (`info["completed"]`) stay done and come
        first in the order, the rest of this expert's plan follows. The arm first backs off
        and returns to the episode's home posture, as between its own tasks."""
        assert self._script is not None, "call reset() at the episode's start first"
        done = [TASKS[int(i)] for i in info.get("completed", [])][: len(self.tasks)]
        left = [t for t in self.tasks if t not in done][: len(self.tasks) - len(done)]
        self.tasks = done + left
        self.mode = ORDERS.index(tuple(TASKS.index(t) for t in self.tasks))
        self.arm.new_waypoint()  # no steady-state error learnt while the policy moved
        self._script = self._episode(left, retreat_first=True)

    def act(self, obs: np.ndarray) -> np.ndarray:
        assert self._script is not None, "call reset() first"
        clean = next(self._script, None)
        if clean is None:  # every task done: hold still
            clean = np.zeros(9)
        self.clean_action = clean.astype(np.float32)
        if self.noise:
            noisy = clean + self.rng.normal(0.0, self.noise, clean.shape)
            return np.clip(noisy, -1.0, 1.0).astype(np.float32)
        return self.clean_action

    # ----- the episode --------------------------------------------------------------
    def _episode(self, tasks: list[str], retreat_first: bool = False) -> Script:
        scripts: dict[str, Callable[[], Script]] = {
            "microwave": self._microwave,
            "kettle": self._kettle,
            "light switch": lambda: self._push_sideways("light_site", -1.0),
            "slide cabinet": lambda: self._push_sideways("slide_site", 1.0),
            "hinge cabinet": self._hinge_cabinet,
            "bottom burner": lambda: self._knob("knob2_site", "bottom burner"),
            "top burner": lambda: self._knob("knob4_site", "top burner"),
        }
        if retreat_first:
            yield from self._retreat()
        for index, task in enumerate(tasks):
            yield from scripts[task]()
            if index < len(tasks) - 1:
                yield from self._retreat()

    def _done(self, task: str, margin: float = 0.0) -> bool:
        return task_distance(self.env.data, task) < task_definitions()[2] - margin

    def _go(
        self,
        target: np.ndarray | Callable[[], np.ndarray],
        grip: float,
        steps: int,
        tol: float = 0.01,
        rotation: np.ndarray | None = None,
        until: Callable[[], bool] | None = None,
        keep_bias: bool = False,
        gain: float | None = None,
    ) -> Script:
        """Move towards `target` for at most `steps` steps, until within `tol` (0: never)
        or until `until()` holds. `keep_bias`: go on correcting by the steady-state error
        the previous move learned (to stay where it brought the hand)."""
        # Free-space moves (with a tolerance) correct their steady-state error; moves in
        # contact (tol 0: pulling a door, turning a knob) must not wind it up.
        if not keep_bias:
            self.arm.new_waypoint()
        for _ in range(steps):
            goal = target() if callable(target) else target
            yield self.arm.action(goal, grip, rotation, integrate=tol > 0, gain=gain)
            if tol and np.linalg.norm(self.arm.position() - goal) < tol and self._aligned(rotation):
                return
            if until is not None and until():
                return

    def _aligned(self, rotation: np.ndarray | None) -> bool:
        target = self.arm.home_rotation if rotation is None else rotation
        return float(np.linalg.norm(rotation_error(target, self.arm.rotation()))) < ROTATION_TOL

    def _retreat(self) -> Script:
        """Back off towards the robot, then return to the home posture in joint space: each
        task then starts from the same arm configuration, whatever the last one left."""
        here = self.arm.position()
        back = np.array([here[0], min(here[1], RETREAT_Y), here[2]])
        yield from self._go(back, OPEN, 12, tol=0.03)
        for _ in range(HOME_STEPS):
            error = self.home_qpos - self.env.data.qpos[:7]
            if float(np.abs(error).max()) < HOME_TOL:
                return
            action = np.zeros(9)
            action[:7] = HOME_GAIN * error / JOINT_STEP_PER_ACTION
            action[7:9] = (OPEN - self.env.data.qpos[7:9]) / JOINT_STEP_PER_ACTION
            yield np.clip(action, -1.0, 1.0)

    def _site(self, name: str) -> np.ndarray:
        return self.env.data.site(name).xpos.copy()

    # ----- the seven scripts --------------------------------------------------------------
    def _push_sideways(self, site: str, direction: float) -> Script:
        """Light switch (to -x) and slide cabinet (to +x): from beside the handle."""
        task = "light switch" if site == "light_site" else "slide cabinet"
        handle = self._site(site)
        side = np.array([-direction * 0.065, 0.0, 0.0])
        yield from self._go(handle + side + [0, -0.1, 0], CLOSED, 30, tol=0.015)
        yield from self._go(handle + side, CLOSED, 20, tol=0.01)
        far = handle + np.array([direction * 0.3, 0.0, 0.0])
        yield from self._go(far, CLOSED, 40, tol=0.01, until=lambda: self._done(task, MARGIN))
        yield from self._go(self.arm.position() + [0, -0.1, 0], CLOSED, 6, tol=0.02)

    def _knob(self, site: str, task: str) -> Script:
        """A burner: grasp the knob, turn the wrist about the knob's axis (world y)."""
        knob = self._site(site)
        yield from self._go(knob + [0, -0.1, 0], OPEN, 30, tol=0.015)
        yield from self._go(knob, OPEN, 20, tol=0.01)
        yield from self._go(knob, CLOSED, 3, tol=0)
        for angle in np.linspace(0.0, 1.2, 7)[1:]:
            turned = rot_y(angle) @ self.arm.home_rotation
            yield from self._go(knob, CLOSED, 2, tol=0, rotation=turned)
            if self._done(task, MARGIN):
                break
        yield from self._go(knob + [0, -0.08, 0], OPEN, 4, tol=0, rotation=turned)

    def _arc(
        self, joint: str, shrink: float, end: float, turn: float, task: str, step: float
    ) -> Script:
        """Pull a door open about `joint`'s (vertical) axis, from where the hand holds it
        towards the angle `end`, `step` radians every ARC_HOLD steps, stopping once the
        task is done. `shrink` < 1 aims slightly inside the arc, so the hand keeps pulling
        the handle towards the hinge instead of sliding off it; the hand turns `turn` times
        the door's angle."""
        hinge = self.env.data.joint(joint).xanchor.copy()
        radius = (self.arm.position() - hinge) * np.array([shrink, shrink, 1.0])
        rotation = self.arm.home_rotation
        count = max(1, int(round(abs(end) / step)))
        for angle in np.linspace(0.0, end, count + 1)[1:]:
            rotation = rot_z(angle * turn) @ self.arm.home_rotation
            target = hinge + rot_z(angle) @ radius
            yield from self._go(target, CLOSED, ARC_HOLD, tol=0, rotation=rotation, gain=ARC_GAIN)
            if self._done(task, MARGIN):
                break
        yield from self._go(self.arm.position(), OPEN, 3, tol=0, rotation=rotation)
        yield from self._go(self.arm.position() + [0, -0.06, 0], OPEN, 4, tol=0, rotation=rotation)

    def _grasp(self, point: np.ndarray, rotation: np.ndarray | None = None) -> Script:
        """Line up in front of `point`, move in, close the fingers on it."""
        yield from self._go(point + [0, -0.12, 0], OPEN, 30, tol=0.008, rotation=rotation)
        yield from self._go(point, OPEN, 25, tol=0.006, rotation=rotation)
        # Closing keeps the correction that brought the hand onto the handle.
        yield from self._go(point, CLOSED, GRASP_STEPS, tol=0, rotation=rotation, keep_bias=True)

    def _microwave(self) -> Script:
        yield from self._grasp(self._site("microhandle_site"))
        # Slowly, and turning the hand less than the door: faster or stiffer pulls slip.
        # With action noise 0.02, 7 of 20 pulls slipped at 0.04 rad per ARC_HOLD steps and
        # none of 40 at MICROWAVE_STEP (benchmarks/experts/kitchen_expert.py --noise 0.02).
        yield from self._arc("microwave", 1.0, -1.1, 0.7, "microwave", MICROWAVE_STEP)

    def _hinge_cabinet(self) -> Script:
        # The handle's lower end: the grasp holds there and does not slide along the bar.
        yield from self._grasp(self._site("hinge_site2") + [0.0, 0.02, HINGE_DZ])
        yield from self._arc(
            "right_hinge_cabinet", HINGE_SHRINK, HINGE_END, HINGE_TURN, "hinge cabinet", HINGE_STEP
        )

    def _kettle(self) -> Script:
        # The handle is a bar along x: turn the fingers to close vertically around it.
        vertical = rot_y(np.pi / 2) @ self.arm.home_rotation
        handle = self._site("kettle_site") + [0.0, 0.01, 0.0]
        yield from self._grasp(handle, vertical)
        kettle = self.env.data.qpos[23:26].copy()
        grip_offset = handle - kettle
        goal = np.asarray(task_definitions()[1]["kettle"][:3])
        lift = np.array([0.0, 0.0, 0.06])
        yield from self._go(handle + lift, CLOSED, 10, tol=0.01, rotation=vertical)
        yield from self._go(goal + grip_offset + lift, CLOSED, 30, tol=0.015, rotation=vertical)
        yield from self._go(
            goal + grip_offset + [0, 0, 0.01], CLOSED, 10, tol=0.01, rotation=vertical
        )
        yield from self._go(
            self.arm.position() + [0, -0.1, 0.02], OPEN, 8, tol=0, rotation=vertical
        )


def make_expert(env: KitchenEnv, rng: np.random.Generator, noise: float = 0.0) -> KitchenExpert:
    """Draw 4 of the 7 tasks and their order uniformly with `rng`."""
    order = rng.permutation(len(TASKS))[:4]
    tasks = [TASKS[int(i)] for i in order]
    return KitchenExpert(env, tasks, np.random.default_rng(int(rng.integers(2**63))), noise)
