# Thesis ch. 3.4.1 (Fig. 3.9a): the same circle and stack as ch3_circle_sjs.yaml, with joint
# limits avoided by the classic FIRAS potential field (eq. 3.1-3.6) above the successive-projector
# stack. Physical limits of Table 3.1, critical zone ρ0 = 10°; the gain η is not given by the
# thesis: η = 3 Nm·rad³ stops the joints in the critical zone and shows the oscillations and
# torque peaks of Fig. 3.9a (the study ch3_circle_methods also runs η = 1 and η = 10).
name: ch3_circle_firas
description: "Thesis 3.4.1: circle with Table 3.1 joint limits at 5 ms, classic FIRAS potential field"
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
