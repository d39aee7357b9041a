# Thesis 6.2.1, second simulation (Fig. 6.3-6.4): teaching drill points by hand. The tool (a
# drill) must stay perpendicular to the table: one task holds two rotational coordinates (world
# x and y, m_t = 2); position and the rotation about the drill axis are free. A person pushes the
# end effector with 10 N along +x for 400 ms; the push should move the tool along the free
# coordinates as Newton says (ẍ = Λ⁻¹ f_ext) while the task error follows eq. 2.9.
#
# The run here is OSC (augmented projector); configs/studies/ch6_drill.yaml runs the same
# scenario with DCTS, QP-MT and QP-MD (their task rows with τ_ext as printed, eq. 2.41a-2.43a,
# 6.4e). Not given by the thesis and chosen here: the start configuration (tool pointing down),
# K = 1000 I, D = 63 I as in 6.2.2, the push from 0.3 s to 0.7 s of simulated time (about
# 0.2-0.6 s controller time; commanding starts after the FRI handshake) with 5 ms ramps, and an
# unfiltered external torque estimate.
name: ch6_drill
description: "Thesis 6.2.1: drill teaching, 2-D rotation hold, 10 N along +x for 400 ms"
robot: ../robots/iiwa14/robot.yaml
duration: 1.5
initial:
  q: {deg: [10, 40, -10, -85, 10, 60, 0]}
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
