# Thesis 6.2.2 (Fig. 6.9-6.10): an unmodelled piece of about 4.1 kg hangs at the flange; the
# controller's model has only the robot. The only task holds two rotational coordinates of the
# tool (world x and y, m_t = 2) with K = 1000 I, D = 63 I (unit-mass OSC, D ≈ 2√K); the
# translation is free, so the end effector is expected to fall as Newton says while the
# orientation is held.
#
# The piece acts here as its weight, a constant scripted force of 4.1 kg · 9.81 m/s² at its
# centre of mass (5 cm below the flange), present from the start. On the LBR the weight of an
# unmodelled piece appears in the robot's external torque estimate, which the thesis's QP and
# DCTS task rows use (eq. 2.41a-2.43a, 6.4e: external_torque_in_tasks: true). The simulator's
# `payload` block adds the piece's mass to the MuJoCo model, whose own dynamics the external
# torque estimate is computed from (drivers/mujoco_fri/estimator.py), so a `payload` never shows
# in the estimate; the study runs it as well (`*_payload` runs: the piece with its inertia).
#
# The run here is OSC (augmented projector, Algorithm 1, no τ_ext term); the study
# configs/studies/ch6_payload.yaml runs the same scenario with DCTS, QP-MD and QP-MT.
# Not given by the thesis and chosen here: the start configuration (tool pointing down; a
# posture where the QP-MD reaction is upward at rest, as in the thesis: in 201 of 668 random
# tool-down postures it is, see tests/scenario/test_ch6_payload.py), the centre of mass, and the
# 0.2 s window (the translation is uncontrolled: longer runs end in a joint limit).
name: ch6_payload
description: "Thesis 6.2.2: unmodelled 4.1 kg at the flange, 2-D rotation hold K = 1000, D = 63"
robot: ../robots/iiwa14/robot.yaml
duration: 0.2
initial:
  q: {deg: [9, 46, -2, -64, 1, 54, 14]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  wrenches:
    - name: payload_weight
      body: flange
      point: [0.0, 0.0, 0.05]
      force: [0.0, 0.0, -40.221]
      t0: 0.0
controller:
  solver: {kind: augmented}
  tasks:
    - kind: orientation
      name: rotation
      frame: tcp
      axes: [x, y]
      stiffness: 1000.0
      damping: 63.0
