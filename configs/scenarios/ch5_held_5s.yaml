# Thesis 5.2.2, aspect 3 (Table 5.4): the smooth scan of ch5_scan_smooth.yaml; at 3 s a person
# pulls the tool out of the trajectory zone (20 N for 1 s) and then holds it where it is for 5 s
# (a stiff hand: a 3000 N/m, 150 N·s/m spring from the flange to the point where it was at 3.8 s),
# then lets go. The path is time invariant, so the scan resumes as after a 1 s hold
# (ch5_held_1s.yaml): same energy peak, completion delayed by the hold only.
name: ch5_held_5s
description: Thesis 5.2.2 - TIMC scan pulled out and held still for 5 s by a scripted hand, then released
robot: ../robots/iiwa14/robot.yaml
duration: 19.0
initial:
  q: {deg: [0.0, 55.0, 0.0, -82.6, 0.0, 42.5, 0.0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  wrenches:
    - {name: pull, body: flange, force: [0.0, 20.0, 0.0], t0: 3.0, t1: 4.0, ramp: 0.2}
    - {name: hold, body: flange, t0: 3.8, t1: 8.8, ramp: 0.1, spring: {stiffness: 3000.0, damping: 150.0}}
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
    # A joint posture, not the inertia-weighted damper of the scans: the hand holds the flange
    # while the task turns the tool about it; without a restoring posture the wrist drifts to
    # the joint-5 hardware limit during a 5 s hold (session ends).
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
