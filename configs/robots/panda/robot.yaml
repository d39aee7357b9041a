# Franka Emika Panda (arm only): hardware facts only, from Franka's "Robot and interface
# specifications" (FCI documentation). Experiment-specific (virtual) limits live in the scenario
# configs. Kinematic and dynamic sources: see the comment at the top of panda.urdf.
name: panda
urdf: panda.urdf
frames:
  base: panda_link0
  flange: panda_link8
  tcp: panda_tcp
  elbow: panda_elbow
limits:
  position_min: [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
  position_max: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
  velocity_max: [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100]
  torque_max: [87, 87, 87, 87, 12, 12, 12]
  acceleration_max: [15, 7.5, 10, 12.5, 15, 20, 20]
