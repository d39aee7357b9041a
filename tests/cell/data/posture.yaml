# A short joint-space motion for the cell tests: a posture task pulls the arm from the initial
# posture to a target; joint damping as the last task; joint limits (SJS) on.
name: cell_posture
description: posture step with joint damping and joint limits, for the cell tests
robot: ../../../configs/robots/iiwa14/robot.yaml
duration: 0.5
initial:
  q: {deg: [0, 30, 0, -60, 0, 60, 0]}
sim:
  # 5 missed replies end a session (bad fraction 0.05 > 0.04); a reply is on time within 0.9 ms,
  # and a late one weighs a tenth of a miss (keeps realtime tests steady on a loaded machine)
  quality: {good_max: 0.04, late_fraction: 0.9, late_weight: 0.1}
controller:
  solver: {kind: successive}
  tasks:
    - kind: joint_posture
      target: {deg: [20, 40, -10, -70, 10, 50, 10]}
      stiffness: 25
    - kind: joint_damping
      damping: 5
  constraints:
    - kind: joint_limits
      velocity_max: {deg: [60, 60, 60, 60, 60, 60, 60]}
      acceleration_max: {deg: [500, 500, 500, 500, 500, 500, 500]}
