# Thesis 6.2.1, second simulation (Fig. 6.3-6.4): teaching drill points by hand. The tool (a
# drill) must stay perpendicular to the table: one task holds two rotational coordinates (world
# x and y, m_t = 2); position and the rotation about the drill axis are free. A person pushes the
# end effector with 10 N along +x for 400 ms; the push should move the tool along the free
# coordinates as Newton says (ẍ = Λ⁻¹ f_ext) while the task error follows eq. 2.9.
#
# The run here is OSC (augmented projector); configs/studies/ch6_drill.yaml runs the same
# scenario with DCTS, QP-MT and QP-MD (their task rows with τ_ext as printed, eq. 2.41a-2.43a,
# 6.4e).
#
# Start: "the end effector starts with an orientation that locates the drill perpendicular to
# the table": the tool's z axis is the world's -z exactly (joints 5 and 6 solved for it from
# [10, 40, -10, -85, ·, ·, 0]°). Only then is the rotation about the drill axis the task's null
# space: with a tilted drill (4.7° in an earlier start) the world-x/y rotation rows contain
# joint 7 (J[x,y], 7 = [-0.074, 0.036]), and a solver that minimises torque (QP-MT) realises the
# task with the nearly massless joint 7 (link inertia about its axis 1e-3 kg m², no rotor
# inertia in the emulated robot), which then spins at up to 21x its velocity limit.
#
# Hardware limits: the push alone drives the robot past them (linearised at the start, the
# OSC response to 10 N needs 2.1x joint 4's 75°/s after 400 ms; no tool-down posture at table
# height stays below 1.2x), and without damping in the null space the motion goes on after the
# push until a joint leaves its range (then the robot rejects the commanded positions and
# stops). The stack therefore carries the robot's own limits as a constraint (SJS for OSC,
# ch. 4.2; rows of eq. 4.13 / 6.4d-e for the QPs and DCTS): positions 5° inside the hardware
# range (Table 6.1), velocities 5°/s below the hardware limits. The acceleration box only
# shapes the braking (the wrist reaches several hundred rad/s² under the push): 20000°/s².
#
# Not given by the thesis and chosen here: the start configuration, K = 1000 I, D = 63 I as in
# 6.2.2, the push from 0.3 s to 0.7 s of simulated time (0.196-0.596 s controller time;
# commanding starts after the FRI handshake) with 5 ms ramps, on the TCP (the flange centre, on
# joint 7's axis), and an unfiltered external torque estimate.
name: ch6_drill
description: "Thesis 6.2.1: drill teaching, 2-D rotation hold, 10 N along +x for 400 ms"
robot: ../robots/iiwa14/robot.yaml
duration: 1.5
initial:
  q: {deg: [10, 40, -10, -85, 7.767394, 55.677653, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 0.0
  wrenches:
    - name: push_x
      body: tcp
      point: [0.0, 0.0, 0.0]
      force: [10.0, 0.0, 0.0]
      t0: 0.3
      t1: 0.7
      ramp: 0.005
controller:
  solver: {kind: augmented}
  tasks:
    - kind: orientation
      name: rotation
      frame: tcp
      axes: [x, y]
      stiffness: 1000.0
      damping: 63.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_margin: {deg: 5}
      velocity_max: {deg: [80, 80, 95, 70, 125, 130, 130]}
      acceleration_max: {deg: [20000, 20000, 20000, 20000, 20000, 20000, 20000]}
