# Thesis 6.2.1, third simulation (Fig. 6.5-6.8, Table 6.2): the tool centre goes from the centre
# of an octagon (radius 0.3 m, y-z plane, centre [0.55, -0.05, 0.22] m) to each vertex and back
# ("star"), heading to each point at 0.85 m/s (eq. 4.27) and switching within 1 mm; joint
# limits of Table 6.1 (positions, velocities; torque ±100 Nm). The thesis's start q_ini lies
# beyond the Table 6.1 position limits of joints 2 and 6 (117.5° and 116.3° > 115°): the limits
# push those joints back from the first cycle.
#
# The run here is the projector solver of ch. 4.2 (augmented projectors with the SJS loop on the
# joint limits) without torque limits. configs/studies/ch6_octagon.yaml runs it with the thesis's
# naive clipping of the torque at ±100 Nm (`torque_clip`) and DCTS with the torque rows
# τ ∈ [-100, 100] Nm (eq. 6.5c).
# Not given by the thesis and chosen here: D = 300 1/s, K = D²/4 (unit-mass OSC, critically
# damped), acceleration limits 3000°/s², a joint damping task D = 10 1/s below the star, an
# unfiltered external torque estimate. The gains and acceleration limits decide whether ±100 Nm
# binds at all: with D = 40 and 300°/s² the acceleration limits cap the torques at 58 Nm and the
# clipping never acts; with 3000°/s² and D = 300 the vertices need more than 100 Nm. Acceleration
# limits far above what ±100 Nm can deliver (10000°/s²) make the velocity boxes and the torque
# rows conflict (DCTS: failed cycles, the controller's stop fallback).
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
      stiffness: 22500.0
      damping: 300.0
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
      acceleration_max: {deg: [3000, 3000, 3000, 3000, 3000, 3000, 3000]}
