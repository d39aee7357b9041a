# Thesis 4.6.3, robot 2 (the obstacle): its base 0.7 m along +y from robot 1's; from the same q0
# its TCP goes to the same target midway (0.35 m along -y in its base frame) and back, with its
# own controller and no obstacle avoidance.
name: two_iiwa_r2
description: Thesis 4.6.3 robot 2 - TCP to the common target and back, no avoidance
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
      impedance: iwis
      stiffness: [20, 20, 20, 20, 10, 10, 5]
      damping_ratio: 1.0
    - kind: joint_damping
      name: damping
      damping: 5.0
