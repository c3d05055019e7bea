# The default robot config of `vqbet deploy --robot stretch` (see docs/deploy.md).
# Action: dx, dy, dz (metres, base frame), dyaw (radians), gripper (0 closed .. 1 open).
limits:
  # Per step, at 10 Hz: at most 2 cm of translation per axis and 0.1 rad of wrist yaw
  # (the gripper command is absolute, so it has no per-step cap).
  max_step: [0.02, 0.02, 0.02, 0.1, .inf]
  # The gripper command is an opening fraction.
  low: [-.inf, -.inf, -.inf, -.inf, 0.0]
  high: [.inf, .inf, .inf, .inf, 1.0]
driver:
  # Joint targets stay inside these ranges (metres, radians).
  lift_range: [0.2, 1.05]
  arm_range: [0.0, 0.5]
  wrist_yaw_range: [-1.3, 3.0]
  # The base drives at most this far (metres) from where the episode began.
  base_travel: 0.5
  # stretch_gripper positions for closed and open.
  gripper_closed: -50.0
  gripper_open: 50.0
  # The arm extends along the base's -y axis.
  arm_sign: -1.0
  # Velocity caps (m/s, rad/s) given with every command.
  base_speed: 0.05
  lift_speed: 0.05
  arm_speed: 0.05
  wrist_speed: 0.5
