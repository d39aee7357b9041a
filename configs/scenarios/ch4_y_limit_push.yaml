# Thesis 4.6.1, pHRI with a conflict (Table 4.2, Fig. 4.6): the elbow-roof experiment
# (ch4_elbow_roof.yaml, same Table 4.1 reading) plus the limit y_EE <= 0.2 m on the end effector,
# which the circle (y in [-0.04, 0.66] m) crosses between about 4.5 s and 16.5 s: the task must be
# sacrificed in y only (x and z keep tracking), smoothly through the singular transition of the
# projected task Jacobian (eq. 2.32-2.38), while a person pushes: the forearm towards the wall,
# the elbow against its roof, and the forearm away from the wall.
# Robot-side details as in ch4_fast_circle.yaml: the unfiltered model-based external torque
# estimate (a perfect model) and a braking fraction of 0.9 on every row.
name: ch4_y_limit_push
description: Thesis 4.6.1, Tables 4.1 + 4.2 - circle vs y_EE <= 0.2 m conflict, elbow roof, scripted pushes
robot: ../robots/iiwa14/robot.yaml
duration: 25.0
initial:
  q: {deg: [50, 80, -90, -97, 0, 100, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  ext_torque_filter_hz: 0.0     # perfect model: the unfiltered model-based estimate
  wrenches:
    # The pushes act on the forearm (link 5) and the elbow (link 4): on this model a force at the
    # flange accelerates the light wrist by 7-11 rad/s^2 per newton (M77 = 0.001 kg m^2, no rotor
    # inertia), beyond Table 4.1's 300 deg/s^2 from about 1 N on, so the wrist joints saturate at
    # their acceleration limits and yield (eq. 3.18-3.19) instead of the arm.
    - name: push_into_wall      # forearm pushed towards +y while the end effector slides on y = 0.2 m
      body: iiwa_link_5
      force: [0.0, 20.0, 0.0]
      t0: 7.0
      t1: 9.0
      ramp: 0.5
    - name: push_elbow_up       # elbow pushed up against its roof
      body: iiwa_link_4
      force: [0.0, 0.0, 40.0]
      t0: 12.5
      t1: 14.0
      ramp: 0.5
    - name: push_away           # forearm pulled away from the wall and down
      body: iiwa_link_5
      force: [0.0, -20.0, -20.0]
      t0: 19.0
      t1: 20.5
      ramp: 0.5
controller:
  solver: {kind: augmented}
  tasks:
    - kind: cartesian_position
      name: ee_circle
      frame: tcp
      coordinates: [x, y, z]
      stiffness: 800.0
      damping: 56.568542494923804   # 2 sqrt(800): critically damped unit mass
      reference:
        kind: circle
        radius: 0.35
        plane: yz
        phase: 3.141592653589793
        angular_speed: 0.314
        ramp_time: 1.0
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
    - kind: cartesian_wall
      name: elbow_roof
      frame: elbow
      axis: z
      max: 0.5
      velocity_max: 0.2
      velocity_min: -0.06
      acceleration_max: 0.2
      braking_fraction: 0.9
    - kind: cartesian_wall
      name: ee_y_limit
      frame: tcp
      axis: y
      max: 0.2
      velocity_max: 0.3
      acceleration_max: 0.2
      braking_fraction: 0.9
