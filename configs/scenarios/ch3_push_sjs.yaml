# Thesis ch. 3.4.2, last experiment (Fig. 3.13): a person pushes the robot, trying to drive its
# joints to their upper and lower limits, while SJS (eq. 3.11-3.19 with the external torque of
# eq. 3.18-3.19) keeps every joint inside its position, velocity and acceleration limits and the
# robot stays friendly (it yields along the push and neither kicks nor vibrates).
#
# The stack and limits of ch3_circle_sjs.yaml (δt = 5 ms, successive projectors, K1 = 400,
# D1 = 40, D2 = 40, Table 3.1 limits with ρ0 = 10°), the main task holding the end-effector
# position. Five pushes of a hand (forces of 40-80 N on the elbow and the wrist, each ramped up
# and down over 1 s) move the arm in the null space of the main task: joint 6 is driven to its
# upper and later its lower limit and joint 4 to its lower limit; each push goes on after the
# joint has reached its limit.
#
# Wrench times t0/t1 are simulator time (commanding starts about 0.5 s later, after the FRI
# handshake). External torque: the robot's estimate (default 20 Hz low-pass). SJS holds a
# saturated joint against the *estimated* external torque (eq. 3.19), so the estimate's lag during
# a push's ramp leaves an acceleration error M⁻¹ Δτ_ext, felt most by the light wrist joints
# (joint 6: Λ ≈ 0.008 kg m²); the study ch3_push also runs an unfiltered estimate and pushes
# ramped in 0.3 s.
name: ch3_push_sjs
description: "Thesis 3.4.2 / Fig. 3.13: a person pushes the joints towards their limits, SJS at 5 ms"
robot: ../robots/iiwa14/robot.yaml
duration: 22.0
initial:
  q: {deg: [0, 45, 0, -90, 0, 45, 0]}
sim:
  control_period: 0.005
  physics_dt: 0.0005
  wrenches:
    - {name: elbow_down, body: iiwa_link_4, force: [0, 0, -40], t0: 1.0, t1: 4.5, ramp: 1.0}
    - {name: elbow_up, body: iiwa_link_4, force: [0, 0, 80], t0: 5.0, t1: 9.5, ramp: 1.0}
    - {name: elbow_forward, body: iiwa_link_4, force: [60, 0, 0], t0: 10.0, t1: 14.0, ramp: 1.0}
    - {name: elbow_side, body: iiwa_link_4, force: [0, 60, 0], t0: 14.5, t1: 18.0, ramp: 1.0}
    - {name: wrist_side, body: iiwa_link_6, force: [0, 40, 0], t0: 18.5, t1: 21.5, ramp: 1.0}
controller:
  solver: {kind: successive}
  tasks:
    - kind: cartesian_position
      name: hold
      frame: tcp
      coordinates: [x, y, z]
      stiffness: 400.0
      damping: 40.0
    - kind: joint_damping
      name: damping
      damping: 40.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_min: {deg: [-160, -110, -160, -110, -160, -110, -165]}
      position_max: {deg: [160, 110, 160, 110, 160, 110, 165]}
      velocity_max: {deg: [100, 110, 100, 130, 130, 180, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
