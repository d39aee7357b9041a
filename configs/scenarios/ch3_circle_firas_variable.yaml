# Thesis ch. 3.4.1 (Fig. 3.9b): the same circle and stack as ch3_circle_sjs.yaml, with FIRAS with
# variable gain (eq. 3.7-3.10): a damping zone outside the critical zone (ρ0 = 10°) in which the
# gain of eq. 3.10 brakes a joint moving towards its limit to zero speed at the critical zone,
# and the classic field (η = 3 Nm·rad³, as ch3_circle_firas.yaml) inside it. Damping-zone
# threshold ρ̃0 = 30° (in the shifted distance ρ̃ = ρ + ρ0: the zone is 10°-20° from the limit);
# not given by the thesis.
name: ch3_circle_firas_variable
description: "Thesis 3.4.1: circle with Table 3.1 joint limits at 5 ms, FIRAS with variable gain"
robot: ../robots/iiwa14/robot.yaml
duration: 20.0
initial:
  q: {deg: [0, 30, 0, -80, 70, 60, 161]}
sim:
  control_period: 0.005
  physics_dt: 0.0005
controller:
  solver:
    kind: firas
    hierarchy: {kind: successive}
    position_min: {deg: [-170, -120, -170, -120, -170, -120, -175]}
    position_max: {deg: [170, 120, 170, 120, 170, 120, 175]}
    critical_distance: {deg: 10}
    eta: 3.0
    variable_gain: true
    damping_distance: {deg: 30}
  tasks:
    - kind: cartesian_position
      name: circle
      frame: tcp
      coordinates: [x, y, z]
      stiffness: 400.0
      damping: 40.0
      reference:
        kind: circle
        radius: 0.2
        plane: yz
        angular_speed: 0.314
        ramp_time: 1.0
    - kind: joint_damping
      name: damping
      damping: 40.0
