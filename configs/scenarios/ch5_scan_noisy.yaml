# Thesis 5.2.1 (Table 5.3, model 3): the same scan on the noisy phantom: vertex noise, three abrupt
# steps and four holes (waypoints in holes are dropped: uneven spacing, abrupt normals). Table 5.1
# parameters; the tool axis follows the
# inward surface normal (two rotation rows; the rotation about the tool axis is left to the
# null-space posture), joint limits of chapter 4 (SJS) on, augmented projectors.
# The tool starts 57 mm from the first waypoint (interaction zone) and approaches at s_int.
name: ch5_scan_noisy
description: Thesis 5.2.1 model 3 - TIMC spiral scan on the noisy phantom (holes, steps, abrupt normals), no interaction
robot: ../robots/iiwa14/robot.yaml
duration: 10.0
initial:
  q: {deg: [0.0, 55.0, 0.0, -82.6, 0.0, 42.5, 0.0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
controller:
  solver: {kind: augmented}
  tasks:
    - kind: timc
      name: timc
      frame: tcp
      path: {kind: phantom_spiral, variant: noisy, n_w: 400}
      r_d: 0.012
      r_i: 0.02
      r_e: 0.03
      s_int: 0.048
      s_tr: 0.08
      stiffness: 400.0
      damping: 40.0
      orientation: {axes: tool_axis, stiffness: 400.0, damping: 40.0, max_speed: 1.0, smoothing: 0.02}
    - kind: joint_posture
      name: posture
      impedance: iwis
      stiffness: [60, 60, 40, 40, 20, 10, 5]
      damping_ratio: 0.9
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_margin: {deg: 5}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
