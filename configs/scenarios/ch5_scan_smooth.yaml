# Thesis 5.2.1 (Table 5.3, model 1): the TIMC traces a spiral of n_w = 400 waypoints projected on a
# smooth breast-like phantom, without interaction. Table 5.1 parameters; the tool axis follows the
# inward surface normal (two rotation rows; the rotation about the tool axis is left to the
# null-space joint damper), joint limits of chapter 4 (SJS) on, augmented projectors.
# The tool starts 57 mm from the first waypoint (interaction zone) and approaches at s_int.
name: ch5_scan_smooth
description: Thesis 5.2.1 model 1 - TIMC spiral scan on the smooth phantom, no interaction
robot: ../robots/iiwa14/robot.yaml
duration: 9.0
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
      path: {kind: phantom_spiral, variant: smooth, n_w: 400}
      r_d: 0.012
      r_i: 0.02
      r_e: 0.03
      s_int: 0.048
      s_tr: 0.08
      stiffness: 400.0
      damping: 40.0
      orientation: {axes: tool_axis, stiffness: 400.0, damping: 40.0, max_speed: 1.0, smoothing: 0.02}
    # Null space: the thesis's joint damper (eq. 3.20, tau = N M (-D2 dq)) with the joint
    # inertia on its diagonal: damping_j = 20/s * M_jj(q0) / (1 kg m^2). The projector solvers
    # realise a last J = I task in the Euclidean metric, so these weights make the null-space
    # velocity settle on the inertia-weighted least-norm one (close to the minimum kinetic
    # energy) instead of spinning the heavy joints 1 and 3 with the tool axis (0.22 J).
    - kind: joint_damping
      name: damping
      damping: [41.0, 46.0, 11.0, 11.0, 0.24, 0.18, 0.02]
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_margin: {deg: 5}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
