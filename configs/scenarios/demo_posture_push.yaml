# Default demo: the tool centre point draws a circle (operational-space impedance), the elbow
# posture is held in the null space, a person pushes the end effector for one second; the arm
# yields in the direction of the push and resumes the circle when released.
name: demo_posture_push
description: TCP circle + null-space posture + joint damping on the MuJoCo LBR iiwa 14, pushed at the flange
robot: ../robots/iiwa14/robot.yaml
duration: 6.0
initial:
  q: {deg: [0, 30, 0, -80, 0, 60, 0]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
  wrenches:
    - name: push
      body: flange
      force: [0.0, 0.0, -20.0]
      t0: 2.5
      t1: 3.5
      ramp: 0.1
controller:
  solver: {kind: augmented}
  tasks:
    - kind: cartesian_position
      name: tcp_circle
      frame: tcp
      stiffness: 400.0
      damping_ratio: 1.0
      reference:
        kind: circle
        radius: 0.08
        plane: yz
        angular_speed: 1.5
        ramp_time: 0.5
    - kind: joint_posture
      name: posture
      impedance: iwis
      stiffness: [100, 100, 60, 60, 20, 10, 5]
      damping_ratio: 0.9
    - kind: joint_damping
      name: damping
      damping: 5.0
  constraints:
    # The iiwa 14's hardware position limits less 5°, its hardware velocities and 300°/s²:
    # Saturation in Joint Space keeps every joint inside them, pushes and session restarts included.
    - kind: joint_limits
      name: joint_limits
      position_margin: {deg: 5}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
