# Thesis 4.6.3, robot 1 with pushes: as r1.yaml, and a person pushes robot 1's forearm (link 5)
# towards robot 2 between t = 0.5 s and 4.9 s (25 N along +y, 0.3 s ramps) and, as in the thesis,
# shoves it towards robot 2 and lets go between t = 1.5 s and 2.5 s (40 N on the wrist, link 6,
# 50 ms ramps), so that the obstacle rows must hold against an external force (eq. 4.13d: the
# estimated external torque enters).
# The external torque estimate is filtered at 20 Hz, as a robot's estimate is (measured: with the
# exact, unfiltered estimate and the 25 N push alone the shortest distance stayed at 0.0400 m).
#
# Thesis 4.6.3, robot 1: from q0 = [0, 20, 0, -90, 0, 90, 0] deg the TCP goes to the target midway
# between the two bases (0.35 m along +y) and back, speed limited at 0.5 m/s (eq. 4.27-4.28); it
# avoids robot 2 with critical points from the cell's geometry process: safe distance 0.04 m,
# relative approach speed <= 0.4 m/s. Data older than 5 ms holds the rows (no approach towards
# the last known points); older than 105 ms every joint brakes to rest (stop rows) until fresh
# data returns.
name: two_iiwa_r1_push
description: Thesis 4.6.3 robot 1 pushed towards robot 2 - TCP to the common target and back, avoiding robot 2 (bus critical points)
robot: ../../robots/iiwa14/robot.yaml
duration: 5.0
initial:
  q: {deg: [0, 20, 0, -90, 0, 90, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 20.0
  wrenches:
    - {name: push_towards_r2, body: iiwa_link_5, force: [0.0, 25.0, 0.0], t0: 0.5, t1: 4.9, ramp: 0.3}
    - {name: shove_wrist, body: iiwa_link_6, force: [0.0, 40.0, 0.0], t0: 1.5, t1: 2.5, ramp: 0.05}
controller:
  solver: {kind: augmented}
  stop_damping: 1.0   # fallback damping when the stack stops (the default 5 rattles joint 7 at 1 kHz)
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
      impedance: iwis
      stiffness: [20, 20, 20, 20, 10, 10, 5]
      damping_ratio: 1.0
    - kind: joint_damping
      name: damping
      damping: 5.0
  constraints:
    # the robot's joint limits (thesis Table 4.1's speeds and accelerations): without them the
    # avoidance whips the light wrist (joint 6 at 4.9 rad/s in the approach)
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
      # every row within the geometry's range (cutoff 0.3 m) is active, as in the thesis: the two
      # TCPs close at up to 1 m/s, which needs (1 - 0.4^2) / (2 * 0.9 * 4) = 0.12 m to brake to v_max
      activation: 0.26
      max_age: 0.005
      brake_after: 0.1
      braking_fraction: 0.9
