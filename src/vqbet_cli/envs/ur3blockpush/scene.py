"""The UR3 BlockPush scene as MJCF: a UR3 arm built from its published kinematics, a table,
two blocks and two goal circles. No meshes: links are capsules, so the model needs no
files beside this one.

The arm follows Universal Robots' Denavit-Hartenberg parameters of the UR3 (d, a, alpha
per joint). Each link is a body whose hinge turns about its own z axis; the next body sits
at (a, 0, d) in it, turned by alpha about x (the DH step Rz(theta) Tz(d) Tx(a) Rx(alpha)).
A vertical rod of PUSHER_LENGTH hangs from the flange; its tip is the end effector, and it
is the only part of the arm that touches anything. Arm bodies are gravity-compensated and
their joints driven by stiff position servos, so the arm goes where the IK puts it.
"""

from __future__ import annotations

import math

# Universal Robots' UR3 DH parameters (metres, radians).
UR3_D = (0.1519, 0.0, 0.0, 0.11235, 0.08535, 0.0819)
UR3_A = (0.0, -0.24365, -0.21325, 0.0, 0.0, 0.0)
UR3_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
LINK_RADIUS = (0.045, 0.04, 0.035, 0.03, 0.03, 0.03)
JOINTS = tuple(f"joint{i}" for i in range(1, 7))

PUSHER_LENGTH = 0.12
PUSHER_RADIUS = 0.012
BLOCK_HALF = 0.02  # blocks are 4 cm cubes
BLOCK_MASS = 0.05
GOAL_RADIUS = 0.05  # a block counts within this of its goal's centre
GOALS = ((0.42, -0.12), (0.42, 0.12))  # goal circle of block 0, of block 1 (x, y)
TIMESTEP = 0.002
# Stiff servos on geared joints: the armature (the motors' reflected inertia) keeps the
# stiffness stable at TIMESTEP; the arm settles on a new target within about 0.03 s.
SERVO_KP = 2000.0
SERVO_KV = 60.0
ARMATURE = 0.1


def _quat_x(angle: float) -> str:
    """The quaternion (w x y z) of a turn by `angle` about x."""
    return f"{math.cos(angle / 2):.12g} {math.sin(angle / 2):.12g} 0 0"


def _arm() -> str:
    """The arm's nested bodies, base to flange, with the pusher rod at the flange."""
    opened, closed = [], []
    pos, quat = "0 0 0", "1 0 0 0"
    for i in range(6):
        d, a = UR3_D[i], UR3_A[i]
        # A capsule along the DH step: from the joint's origin up its z by d, then along
        # the turned x by a (drawn as two segments).
        r = LINK_RADIUS[i]
        geoms = ""
        if d:
            geoms += f'<geom type="capsule" fromto="0 0 0 0 0 {d}" size="{r}" class="link"/>'
        if a:
            geoms += f'<geom type="capsule" fromto="0 0 {d} {a} 0 {d}" size="{r}" class="link"/>'
        if not d and not a:
            geoms += f'<geom type="sphere" size="{r}" class="link"/>'
        opened.append(
            f'<body name="link{i + 1}" pos="{pos}" quat="{quat}" gravcomp="1">'
            f'<joint name="{JOINTS[i]}" axis="0 0 1" range="-6.2832 6.2832"'
            f' armature="{ARMATURE}" damping="2"/>'
            f"{geoms}"
        )
        closed.append("</body>")
        pos, quat = f"{a} 0 {d}", _quat_x(UR3_ALPHA[i])
    # The flange frame's z points out of the wrist; the rod hangs along it.
    tool = (
        f'<body name="flange" pos="{pos}" quat="{quat}" gravcomp="1">'
        f'<geom name="pusher" type="capsule" fromto="0 0 0 0 0 {PUSHER_LENGTH}"'
        f' size="{PUSHER_RADIUS}" mass="0.05" rgba="0.2 0.2 0.2 1" friction="0.3"/>'
        f'<site name="tip" pos="0 0 {PUSHER_LENGTH}" size="0.005"/>'
        "</body>"
    )
    return "".join(opened) + tool + "".join(reversed(closed))


def _block(name: str, rgba: str) -> str:
    return (
        f'<body name="{name}" pos="0.3 0 {BLOCK_HALF}">'
        f'<freejoint name="{name}"/>'
        f'<geom type="box" size="{BLOCK_HALF} {BLOCK_HALF} {BLOCK_HALF}" mass="{BLOCK_MASS}"'
        f' rgba="{rgba}" friction="0.3 0.005 0.0001"/>'
        "</body>"
    )


def _goal(index: int, rgba: str) -> str:
    x, y = GOALS[index]
    return (
        f'<site name="goal{index}" type="cylinder" size="{GOAL_RADIUS} 0.0005"'
        f' pos="{x} {y} 0.0005" rgba="{rgba}"/>'
    )


def scene_xml() -> str:
    """The whole scene's MJCF."""
    actuators = "".join(
        f'<position name="servo{i}" joint="{joint}" kp="{SERVO_KP}" kv="{SERVO_KV}"'
        ' ctrlrange="-6.2832 6.2832"/>'
        for i, joint in enumerate(JOINTS, 1)
    )
    return f"""
<mujoco model="ur3_blockpush">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast"/>
  <default>
    <default class="link">
      <geom contype="0" conaffinity="0" density="1500" rgba="0.6 0.65 0.7 1"/>
    </default>
  </default>
  <visual><global offwidth="256" offheight="256"/></visual>
  <worldbody>
    <light pos="0.3 0 1.5" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="table" type="plane" size="0.8 0.8 0.01" rgba="0.85 0.8 0.7 1"
          friction="0.3 0.005 0.0001"/>
    {_goal(0, "0.85 0.25 0.25 0.5")}
    {_goal(1, "0.25 0.45 0.85 0.5")}
    {_block("block0", "0.85 0.25 0.25 1")}
    {_block("block1", "0.25 0.45 0.85 1")}
    {_arm()}
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>
"""
