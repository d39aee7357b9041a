# Thesis ch. 3.4.2 (Fig. 3.12): limits at the velocity level. The circle of ch3_circle_sjs.yaml
# with r = 0.35 m at 0.314 rad/s (one turn in 20 s), the velocity limits of joints 2 and 3
# reduced to 10°/s and 15°/s (Table 3.2) so that SJS saturates them; positions and accelerations
# as Table 3.1 (SJS virtual limits ρ0 = 10° inside), δt = 5 ms, the same stack (successive
# projectors, K1 = 400, D1 = 40, D2 = 40).
#
# Start configuration (not given by the thesis): joint 6 starts 20° from its limit and reaches it
# after about 1 s; joint 3 then runs at its 15°/s limit (from about 3 s) and joint 2 at its
# 10°/s limit (from about 6.5 s); the task is followed with the joints left free.
name: ch3_velocity_circle_sjs
description: "Thesis 3.4.2 / Fig. 3.12: circle r = 0.35 m with Table 3.2 velocity limits, SJS at 5 ms"
robot: ../robots/iiwa14/robot.yaml
duration: 20.0
initial:
  q: {deg: [0, 40, 0, -60, 0, 90, 0]}
sim:
  control_period: 0.005
  physics_dt: 0.0005
controller:
  solver: {kind: successive}
  tasks:
    - kind: cartesian_position
      name: circle
      frame: tcp
      coordinates: [x, y, z]
      stiffness: 400.0
      damping: 40.0
      reference:
        kind: circle
        radius: 0.35
        plane: yz
        angular_speed: 0.314
        ramp_time: 1.0
    - kind: joint_damping
      name: damping
      damping: 40.0
  constraints:
    - kind: joint_limits
      name: joint_limits
      position_min: {deg: [-160, -110, -160, -110, -160, -110, -165]}
      position_max: {deg: [160, 110, 160, 110, 160, 110, 165]}
      # Table 3.2: joints 2 and 3 reduced.
      velocity_max: {deg: [100, 10, 15, 130, 130, 180, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
