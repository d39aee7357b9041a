# KUKA LBR iiwa 14 R820: hardware facts only. Experiment-specific (virtual) limits live in the
# scenario configs (thesis Tables 3.1, 4.1, 6.1).
name: iiwa14
urdf: iiwa14.urdf
frames:
  base: iiwa_link_0
  flange: flange
  tcp: tcp
  elbow: elbow
limits:
  position_min: {deg: [-170, -120, -170, -120, -170, -120, -175]}
  position_max: {deg: [170, 120, 170, 120, 170, 120, 175]}
  velocity_max: {deg: [85, 85, 100, 75, 130, 135, 135]}
  torque_max: [320, 320, 176, 176, 110, 40, 40]
