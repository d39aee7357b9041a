# Thesis 4.6.1, first experiment (Fig. 4.3-4.5): the end effector follows a circle (r = 0.35 m,
# 0.314 rad/s) with a strict hierarchy (augmented projectors), joint damping as the second task,
# while the joint limits of Table 4.1 and the "virtual roof" z_elbow <= 0.5 m are saturated
# (Fig. 4.1). The successive-projector run of Fig. 4.5 is the same file with
# controller.solver.kind: successive (configs/studies/ch4_elbow_roof.yaml).
#
# Table 4.1 prints q3 in [-115, 165] deg and q4 in [-165, 115] deg; every other joint is the
# iiwa's hardware range shrunk by 5 deg, and -165 deg is outside joint 4's hardware range
# (+-120 deg). The slip is read as swapped signs: q3 in [-165, 165], q4 in [-115, 115].
name: ch4_elbow_roof
description: Thesis 4.6.1, Table 4.1 - EE circle, elbow roof z <= 0.5 m, joint limits, augmented projectors
robot: ../robots/iiwa14/robot.yaml
duration: 25.0
initial:
  q: {deg: [50, 80, -90, -97, 0, 100, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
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
    - kind: cartesian_wall
      name: elbow_roof
      frame: elbow
      axis: z
      max: 0.5
      velocity_max: 0.2
      velocity_min: -0.06
      acceleration_max: 0.2
