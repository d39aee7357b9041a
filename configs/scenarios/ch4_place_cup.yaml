# Thesis 4.6.2, experiment 2 "place a cup" (Fig. 4.8 right, 4.9 b, 4.11; Table 4.3). The only
# task is the height of the place frame F_p (the TCP): z -> 0.10 m, reached with the speed limit
# of eq. 4.27-4.28 (s_max = 0.4 m/s; K = 25 1/s^2, D = 10 1/s, which the thesis does not give for
# 4.6.2: the start asks at most D s_max = 4 m/s^2); joint damping (D2 = 10) is the last task.
# Everything else is a limit:
# - x and y: four planes, each tilted 12 deg from the vertical, that converge downwards onto the
#   placing zone (a 0.10 m square centred at (0.56, 0.00) at the place height); steep enough that
#   a vertical descent at s_max approaches each plane at 0.083 m/s, below its limit. Each row
#   x_p,i is the TCP coordinate along the plane's normal with c_max = d_o - 0.04 (Table 4.3): the
#   physical plane is n.p = max + 0.04, the limit 4 cm inside it; v = +-0.1 m/s, a = +-0.2 m/s^2.
# - tilt: the TCP z axis stays inside a cone of 25 deg around the downward vertical
#   (eq. 4.25-4.26; 20 deg/s, 20 deg/s^2).
# - joints: Table 4.1 (q3/q4 read as +-165/+-115 deg, see ch4_elbow_roof.yaml) except joint 6:
#   +-115 deg, 15 deg/s, 300 deg/s^2 (Table 4.3).
# The start is drawn from initial.random with the run's seed (configs/studies/ch4_cups.yaml runs
# ten seeds; every start of seeds 0-9 lies inside all limits); initial.q is the nominal start
# (tool pointing down, 0.30 m above the zone height). With a perfect model: the unfiltered
# external torque estimate, and a braking fraction of 0.9 on every row (a margin for the small
# mismatch between the predicted and the realised c̈).
name: ch4_place_cup
description: Thesis 4.6.2, Table 4.3 - place a cup - task z only, four converging planes, cone <= 25 deg
robot: ../robots/iiwa14/robot.yaml
duration: 8.0
seed: 0
initial:
  q: {deg: [4, 30, 0, -90, 0, 60, 0]}
  random:
    low: {deg: [-5, 27, -5, -97, -5, 53, -5]}
    high: {deg: [5, 37, 5, -83, 5, 67, 5]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 0.0
controller:
  solver:
    kind: augmented
    # Up to eight rows saturate at once here (four planes, the cone, joint 6 and others); when the
    # saturation loop reports a conflict the arm stops for as long as it lasts instead of for good.
    saturation: {latch_stop: false}
  tasks:
    - kind: cartesian_position
      name: place_height
      frame: tcp
      coordinates: [z]
      stiffness: 25.0
      damping: 10.0
      reference: {kind: goal, position: [0.56, 0.0, 0.10], max_speed: 0.4}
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
    - kind: cartesian_wall     # plane 1, +x side: x <= 0.61 at z = 0.10
      name: plane_px
      frame: tcp
      normal: [0.9781476007338057, 0.0, -0.20791169081775934]
      max: 0.5758788673658457
      velocity_max: 0.1
      acceleration_max: 0.2
      braking_fraction: 0.9
    - kind: cartesian_wall     # plane 2, -x side: x >= 0.51 at z = 0.10
      name: plane_nx
      frame: tcp
      normal: [-0.9781476007338057, 0.0, -0.20791169081775934]
      max: -0.5196464454560169
      velocity_max: 0.1
      acceleration_max: 0.2
      braking_fraction: 0.9
    - kind: cartesian_wall     # plane 3, +y side: y <= 0.05 at z = 0.10
      name: plane_py
      frame: tcp
      normal: [0.0, 0.9781476007338057, -0.20791169081775934]
      max: 0.028116210954914355
      velocity_max: 0.1
      acceleration_max: 0.2
      braking_fraction: 0.9
    - kind: cartesian_wall     # plane 4, -y side: y >= -0.05 at z = 0.10
      name: plane_ny
      frame: tcp
      normal: [0.0, -0.9781476007338057, -0.20791169081775934]
      max: 0.028116210954914355
      velocity_max: 0.1
      acceleration_max: 0.2
      braking_fraction: 0.9
    - kind: rotational_cone
      name: tilt
      frame: tcp
      axis: z
      reference: [0.0, 0.0, -1.0]
      max: {deg: 25}
      velocity_max: {deg: 20}
      acceleration_max: {deg: 20}
      braking_fraction: 0.9
      # Active from 5 deg on. The default (active within 15 deg of the limit) lets the axis enter
      # the active zone faster than 20 deg/s in some starts (seed 9: 28.8 deg/s at 11 deg) and
      # overshoot by 1.8 deg; near 0 deg the angle is ill-conditioned (see rotational_cone.py).
      activation: {deg: 20}
