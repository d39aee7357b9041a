# Thesis 6.2.1, first simulation (Fig. 6.1-6.2): a task of two rotational coordinates (m_t = 2)
# of the tool, rotate 15° about the world x axis while holding the rotation about y; nothing
# else in the stack, so the redundancy (5 DOF) is resolved by the solver alone.
#
# The run here is OSC (augmented projector, Algorithm 1, eq. 6.2); the study
# configs/studies/ch6_rotation.yaml runs the same scenario with DCTS, QP-MT and QP-MD.
# The target is R_d = R_x(15°) R_0 with R_0 the tool orientation at the start configuration
# (quaternion written out; tests/scenario/test_ch6_solvers.py recomputes it).
# Not given by the thesis and chosen here: the start configuration, K = 100 1/s², D = 20 1/s
# (unit-mass OSC, critically damped) and the QP-MD damping D = 10 1/s (QP default).
name: ch6_rotation
description: "Thesis 6.2.1: 2-D rotation task, 15° about world x holding y (OSC / DCTS / QP-MT / QP-MD)"
robot: ../robots/iiwa14/robot.yaml
duration: 3.0
initial:
  q: {deg: [10, 40, -10, -85, 10, 60, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
controller:
  solver: {kind: augmented}
  tasks:
    - kind: orientation
      name: rotation
      frame: tcp
      axes: [x, y]
      stiffness: 100.0
      damping: 20.0
      quaternion_wxyz: [0.04080885, -0.02346947, -0.98795707, -0.14739284]
