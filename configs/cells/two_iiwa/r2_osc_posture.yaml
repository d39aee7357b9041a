# Thesis 4.6.3, robot 2, with a cheaper stack for small hosts: r2.yaml with its IWIS posture and
# joint damping replaced by one OSC joint posture (the augmented solver's closed form). The same
# motion to the common target and back, no avoidance.
name: two_iiwa_r2_osc_posture
description: Thesis 4.6.3 robot 2 with an OSC posture (closed-form hierarchy) - TCP to the common target and back, no avoidance
robot: ../../robots/iiwa14/robot.yaml
duration: 5.0
initial:
  q: {deg: [0, 20, 0, -90, 0, 90, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 0.0
controller:
  solver: {kind: augmented}
  tasks:
    - kind: cartesian_position
      name: tcp
      frame: tcp
      stiffness: 25.0
      damping: 10.0
      reference: {kind: waypoints, relative: true, points: [[0.0, -0.35, 0.0], [0.0, 0.0, 0.0]],
                  tolerance: 0.002, max_speed: 0.5}
    - kind: joint_posture
      name: posture
      stiffness: [20, 20, 20, 20, 10, 10, 5]
      damping_ratio: 1.0
