# Thesis 5.2.2, second experiment (Table 5.4 right): the smooth scan of ch5_scan_smooth.yaml while a
# person pulls the tool out of the trajectory zone three times (scripted 20 N pulls at the flange,
# 0.6 s each, in three horizontal directions). The mode switches to interaction, the speed limit to
# s_int, the spring force stays bounded (D s_int per unit mass), and the scan resumes where it was.
# ch5_pull_baseline.yaml: the same pulls against a fixed-stiffness, time-indexed impedance.
name: ch5_pull_timc
description: Thesis 5.2.2 - TIMC scan with three scripted human pulls out of the trajectory zone
robot: ../robots/iiwa14/robot.yaml
duration: 26.0
initial:
  q: {deg: [0.0, 55.0, 0.0, -82.6, 0.0, 42.5, 0.0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  wrenches:
    - {name: pull1, body: flange, force: [0.0, 20.0, 0.0], t0: 3.0, t1: 3.6, ramp: 0.2}
    - {name: pull2, body: flange, force: [-20.0, 0.0, 0.0], t0: 7.0, t1: 7.6, ramp: 0.2}
    - {name: pull3, body: flange, force: [0.0, -14.0, 14.0], t0: 11.0, t1: 11.6, ramp: 0.2}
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
