# Thesis 4.6.1, high-speed experiment (Fig. 4.7): the circle of ch4_elbow_roof.yaml at
# 2.5133 rad/s (0.88 m/s along the path) with the joint limits of Table 4.1 (same reading of its
# q3/q4 slip); after ten seconds a person pushes the forearm.
#
# Fig. 4.7 plots the joint-space limits only; with the elbow roof of Table 4.1 as well (its
# -0.06 m/s downward speed limit) the fast circle cannot be followed in this plane: the study
# configs/studies/ch4_fast_circle.yaml runs that variant too (bounds hold, the task is sacrificed).
# Robot-side details: the unfiltered model-based external torque estimate (a perfect model) and a
# braking fraction of 0.9 (the realised acceleration under a push differs from the predicted one by
# a few per cent on the light wrist, see service/constraints/shaping.py).
name: ch4_fast_circle
description: Thesis 4.6.1, Fig. 4.7 - circle at 2.5133 rad/s, Table 4.1 joint limits, a push after 10 s
robot: ../robots/iiwa14/robot.yaml
duration: 16.0
initial:
  q: {deg: [50, 80, -90, -97, 0, 100, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 0.0
  wrenches:
    # After ten seconds a person pushes the forearm sideways (link 5: a force at the flange would
    # spin this model's light wrist, see ch4_y_limit_push.yaml); at 2.5 rad/s the push is small.
    - name: push_forearm
      body: iiwa_link_5
      force: [0.0, 15.0, 0.0]
      t0: 10.0
      t1: 11.5
      ramp: 0.5
controller:
  solver: {kind: augmented}
  tasks:
    - kind: cartesian_position
      name: ee_circle
      frame: tcp
      coordinates: [x, y, z]
      stiffness: 800.0
      damping: 56.568542494923804
      reference:
        kind: circle
        radius: 0.35
        plane: yz
        phase: 3.141592653589793
        angular_speed: 2.5133
        ramp_time: 2.0
    - kind: joint_damping
      name: damping
      damping: 10.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_min: {deg: [-165, -115, -165, -115, -165, -115, -170]}
      position_max: {deg: [165, 115, 165, 115, 165, 115, 170]}
      velocity_max: {deg: [100, 120, 110, 130, 130, 180, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
      braking_fraction: 0.9
