# Thesis 4.6.2, experiment 1 "grasp a cup" (Fig. 4.8 left, 4.9 a, 4.10; Table 4.3). The grasp frame
# F_g (the TCP) only needs four coordinates: the main task holds x, y of the cup (0.60, 0.25) and
# the tool axis vertical (rotation about the world x and y axes, tool z pointing down); a
# secondary task pulls z to the cup height 0.30 m; joint damping (D2 = 10) is the last task. The
# goal reaching is speed limited (eq. 4.27-4.28, s_max = 0.4 m/s); the gains (K = 25 1/s^2,
# D = 10 1/s, critically damped unit mass) are not given in the thesis for 4.6.2: chosen so that the
# start towards a goal 0.3 m away asks at most D s_max = 4 m/s^2. Limits that keep the cup
# graspable where the tasks leave freedom:
# - z: two planes tilted 45 deg that converge towards 2 cm above and below F_g as the TCP
#   approaches the cup along +y (rows along their normals, c_max/c_min = d_o - 0.04 as in
#   Table 4.3: the physical planes lie 4 cm outside; v = +-0.1 m/s, a = +-0.2 m/s^2);
# - rotation about z: the tool y axis stays within 25 deg of the vertical plane normal to world x
#   (the grasp direction of the fingers; eq. 4.20-4.24; 20 deg/s, 20 deg/s^2);
# - joints: Table 4.1 (q3/q4 read as +-165/+-115 deg) except joint 6: 15 deg/s (Table 4.3).
# Starts from initial.random with the run's seed (ten seeds in configs/studies/ch4_cups.yaml).
# Perfect model: unfiltered external torque estimate; braking fraction 0.9 on every row.
name: ch4_grasp_cup
description: Thesis 4.6.2, Table 4.3 - grasp a cup - task x, y, theta_x, theta_y; secondary z; z and theta_z limited
robot: ../robots/iiwa14/robot.yaml
duration: 8.0
seed: 0
initial:
  q: {deg: [0, 30, 0, -90, 0, 60, 0]}
  random:
    low: {deg: [-12, 27, -4, -97, -4, 53, -4]}
    high: {deg: [8, 37, 4, -83, 4, 67, 4]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 0.0
controller:
  solver: {kind: augmented}
  tasks:
    - kind: cartesian_position
      name: grasp_xy
      frame: tcp
      coordinates: [x, y]
      stiffness: 25.0
      damping: 10.0
      reference: {kind: goal, position: [0.60, 0.25, 0.30], max_speed: 0.4}
    - kind: orientation
      name: grasp_tilt
      frame: tcp
      axes: [x, y]
      rpy: {deg: [0, 180, 0]}
      stiffness: 25.0
      damping: 10.0
    - kind: cartesian_position
      name: grasp_z
      frame: tcp
      coordinates: [z]
      stiffness: 25.0
      damping: 10.0
      reference: {kind: goal, position: [0.60, 0.25, 0.30], max_speed: 0.4}
    - kind: joint_damping
      name: damping
      damping: 10.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_min: {deg: [-165, -115, -165, -115, -165, -115, -170]}
      position_max: {deg: [165, 115, 165, 115, 165, 115, 170]}
      velocity_max: {deg: [100, 120, 110, 130, 130, 15, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
      braking_fraction: 0.9
    - kind: cartesian_wall     # upper plane: z <= 0.32 + (0.25 - y)
      name: plane_upper
      frame: tcp
      normal: [0.0, 0.7071067811865476, 0.7071067811865476]
      max: 0.4030508652763321
      velocity_max: 0.1
      acceleration_max: 0.2
      braking_fraction: 0.9
    - kind: cartesian_wall     # lower plane: z >= 0.28 - (0.25 - y)
      name: plane_lower
      frame: tcp
      normal: [0.0, -0.7071067811865476, 0.7071067811865476]
      min: 0.021213203435596414
      velocity_max: 0.1
      acceleration_max: 0.2
      braking_fraction: 0.9
    - kind: rotational_plane
      name: yaw
      frame: tcp
      axis: y
      normal: [1.0, 0.0, 0.0]
      max: {deg: 25}
      velocity_max: {deg: 20}
      acceleration_max: {deg: 20}
      braking_fraction: 0.9
