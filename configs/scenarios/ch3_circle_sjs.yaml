# Thesis ch. 3.4.1 (Fig. 3.8 / 3.9c): the end effector follows a circle while joints 5 and 7 run
# into their limits; Saturation in Joint Space (SJS, eq. 3.11-3.19, Fig. 3.7) keeps them inside.
#
# From the thesis: Table 3.1 limits, δt = 5 ms, soft hierarchy with successive projectors (ch. 3,
# "for simplicity ... successive projectors"), eq. 3.20 stack: main task x, y, z of the end effector
# as unit-mass OSC with K1 = 400 I, D1 = 40 I; secondary task joint damping ẍ = -D2 q̇,
# D2 = 40 I. The SJS position limits are virtual limits a critical-zone width (ρ0 = 10°) inside
# the physical limits of Table 3.1 (ch. 3.3: q_max = q̄ - ρ0), so all three methods keep the same
# clearance. Not given by the thesis and chosen here: the circle (r = 0.2 m in the y-z plane at
# 0.314 rad/s, one turn in 20 s, 1 s speed ramp), the start configuration (joint 5 at 70°,
# joint 7 at 161°: joint 5 reaches its limit after about 4 s, joint 7 after about 7 s) and ρ0.
name: ch3_circle_sjs
description: "Thesis 3.4.1: circle with Table 3.1 joint limits at 5 ms, SJS (successive projectors)"
robot: ../robots/iiwa14/robot.yaml
duration: 20.0
initial:
  q: {deg: [0, 30, 0, -80, 70, 60, 161]}
sim:
  control_period: 0.005
  physics_dt: 0.0005
controller:
  solver: {kind: successive}
  tasks:
    - kind: cartesian_position
      name: circle
      frame: tcp
      coordinates: [x, y, z]
      stiffness: 400.0
      damping: 40.0
      reference:
        kind: circle
        radius: 0.2
        plane: yz
        angular_speed: 0.314
        ramp_time: 1.0
    - kind: joint_damping
      name: damping
      damping: 40.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      # Table 3.1 position limits minus ρ0 = 10° (virtual limits), velocities and accelerations.
      position_min: {deg: [-160, -110, -160, -110, -160, -110, -165]}
      position_max: {deg: [160, 110, 160, 110, 160, 110, 165]}
      velocity_max: {deg: [100, 110, 100, 130, 130, 180, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
