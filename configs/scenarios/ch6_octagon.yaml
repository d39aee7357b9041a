# Thesis 6.2.1, third simulation (Fig. 6.5-6.8, Table 6.2): the tool centre goes from the centre
# of an octagon (radius 0.3 m, y-z plane, centre [0.55, -0.05, 0.22] m) to each vertex and back
# ("star"), heading to each point at 0.85 m/s (eq. 4.27) and switching within 1 mm; joint
# limits of Table 6.1 (positions, velocities; torque ±100 Nm).
#
# The run here is the projector solver of ch. 4.2 (augmented projectors with the SJS loop on the
# joint limits). The thesis clips its command torque naively at ±100 Nm; neither the projector
# solvers nor the controller have a torque-limit option (the controller's guard clamps the overlay
# torque only at the robot's hardware limits, 320/320/176/176/110/40/40 Nm), so this run is the
# projector WITHOUT the 100 Nm clipping. configs/studies/ch6_octagon.yaml runs DCTS with the
# torque rows τ ∈ [-100, 100] Nm (eq. 6.5c).
# Not given by the thesis and chosen here: K = 400 I, D = 40 I (unit-mass OSC), a joint damping
# task D = 10 1/s below it, acceleration limits 300°/s², an unfiltered external torque estimate.
name: ch6_octagon
description: "Thesis 6.2.1: octagon star at 0.85 m/s with Table 6.1 limits (projector / DCTS)"
robot: ../robots/iiwa14/robot.yaml
duration: 10.0
initial:
  q: [-0.78, 2.05, 2.07, -1.65, -2.08, 2.03, 0.0]
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 0.0
controller:
  solver: {kind: augmented}
  tasks:
    - kind: cartesian_position
      name: star
      frame: tcp
      coordinates: [x, y, z]
      stiffness: 400.0
      damping: 40.0
      reference:
        kind: polygon
        centre: [0.55, -0.05, 0.22]
        radius: 0.3
        sides: 8
        plane: yz
        through_centre: true
        tolerance: 0.001
        max_speed: 0.85
    - kind: joint_damping
      name: damping
      damping: 10.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_min: {deg: [-165, -115, -165, -115, -165, -115, -170]}
      position_max: {deg: [165, 115, 165, 115, 165, 115, 170]}
      velocity_max: {deg: [100, 110, 100, 130, 130, 180, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
