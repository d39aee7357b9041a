# Thesis 4.6.3, robot 1, with a cheaper stack for small hosts: r1.yaml with its IWIS posture and
# joint damping replaced by one OSC joint posture (same stiffness, damping ratio 1). One OSC task
# above a last joint task is the augmented solver's closed form (`closed_form`: no hierarchy pass
# per saturated row), which halves the controller's step (docs/performance.md). The avoidance is
# unchanged: the same obstacle rows and joint limits, the same safe distance and approach speed
# (tests/geometry/test_osc_posture_variant.py).
#   tools/bench_geometry.py --cell realtime ... --scenario r1=configs/cells/two_iiwa/r1_osc_posture.yaml
name: two_iiwa_r1_osc_posture
description: Thesis 4.6.3 robot 1 with an OSC posture (closed-form hierarchy) - TCP to the common target and back, avoiding robot 2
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
  stop_damping: 1.0
  tasks:
    - kind: cartesian_position
      name: tcp
      frame: tcp
      stiffness: 25.0
      damping: 10.0
      reference: {kind: waypoints, relative: true, points: [[0.0, 0.35, 0.0], [0.0, 0.0, 0.0]],
                  tolerance: 0.002, max_speed: 0.5}
    - kind: joint_posture
      name: posture
      stiffness: [20, 20, 20, 20, 10, 10, 5]
      damping_ratio: 1.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_min: {deg: [-165, -115, -165, -115, -165, -115, -170]}
      position_max: {deg: [165, 115, 165, 115, 165, 115, 170]}
      velocity_max: {deg: [100, 120, 110, 130, 130, 180, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
      braking_fraction: 0.9
    - kind: obstacle
      name: robot2
      source: bus
      scene: scene.yaml
      robot: r1
      safe_distance: 0.04
      approach_velocity_max: 0.4
      braking: 4.0
      activation: 0.26
      max_age: 0.005
      brake_after: 0.1
      braking_fraction: 0.9
