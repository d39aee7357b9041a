# Model-error study, framework core, ch. 4 (Cartesian and rotational limits): each scenario rerun with the simulated robot differing
# from the controller's model, and a table of the worst limit violations (ground truth) beside
# the thesis's real-robot figures (position <= 1 %, orientation <= 2 deg, velocity <= 2 %;
# docs/reliability.md).
# The perturbations (simulation only: the controller keeps the nominal URDF model):
#   mass_p10 / mass_m10  every link mass (and inertia) x1.1 / x0.9
#   payload_2kg          2 kg at 5 cm beyond the flange, not compensated by the robot
#   friction             dry friction 2 / 2 / 1.2 / 1.2 / 0.8 / 0.4 / 0.4 Nm and 0.1 Nm s/rad damping
#   noise                encoder noise 5 µrad (1 µrad steps), torque sensor noise 0.2 Nm (0.01 Nm steps)
#   combined             links +10 %, the payload, friction and noise together
#
#   .venv/bin/phri study run configs/studies/model_error_ch4.yaml --out out/model_error_ch4
name: model_error_ch4
description: "Model error (framework core, ch. 4 (Cartesian and rotational limits)): link masses +-10 %, 2 kg payload, friction, sensor noise"
runs:
  - label: ch4_roof.nominal
    scenario: ../scenarios/ch4_elbow_roof.yaml
  - label: ch4_roof.mass_p10
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: &mass_p10 {sim.mismatch: {mass_scale: 1.1, inertia_scale: 1.1}}
  - label: ch4_roof.mass_m10
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: &mass_m10 {sim.mismatch: {mass_scale: 0.9, inertia_scale: 0.9}}
  - label: ch4_roof.payload_2kg
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: &payload {sim.payload: {body: flange, mass: 2.0, com: [0.0, 0.0, 0.05], inertia: [0.003, 0.003, 0.002]}}
  - label: ch4_roof.friction
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: &friction {sim.friction: [2.0, 2.0, 1.2, 1.2, 0.8, 0.4, 0.4], sim.damping: 0.1}
  - label: ch4_roof.noise
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: &noise {sim.noise: {position_std: 5.0e-6, position_quantum: 1.0e-6, torque_std: 0.2, torque_quantum: 0.01}}
  - label: ch4_roof.combined
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: &combined {sim.mismatch: {mass_scale: 1.1, inertia_scale: 1.1}, sim.payload: {body: flange, mass: 2.0, com: [0.0, 0.0, 0.05], inertia: [0.003, 0.003, 0.002]}, sim.friction: [2.0, 2.0, 1.2, 1.2, 0.8, 0.4, 0.4], sim.damping: 0.1, sim.noise: {position_std: 5.0e-6, position_quantum: 1.0e-6, torque_std: 0.2, torque_quantum: 0.01}}
  - label: ch4_y_limit.nominal
    scenario: ../scenarios/ch4_y_limit_push.yaml
  - label: ch4_y_limit.mass_p10
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides: *mass_p10
  - label: ch4_y_limit.mass_m10
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides: *mass_m10
  - label: ch4_y_limit.payload_2kg
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides: *payload
  - label: ch4_y_limit.friction
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides: *friction
  - label: ch4_y_limit.noise
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides: *noise
  - label: ch4_y_limit.combined
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides: *combined
  - label: ch4_grasp.nominal
    scenario: ../scenarios/ch4_grasp_cup.yaml
  - label: ch4_grasp.mass_p10
    scenario: ../scenarios/ch4_grasp_cup.yaml
    overrides: *mass_p10
  - label: ch4_grasp.mass_m10
    scenario: ../scenarios/ch4_grasp_cup.yaml
    overrides: *mass_m10
  - label: ch4_grasp.payload_2kg
    scenario: ../scenarios/ch4_grasp_cup.yaml
    overrides: *payload
  - label: ch4_grasp.friction
    scenario: ../scenarios/ch4_grasp_cup.yaml
    overrides: *friction
  - label: ch4_grasp.noise
    scenario: ../scenarios/ch4_grasp_cup.yaml
    overrides: *noise
  - label: ch4_grasp.combined
    scenario: ../scenarios/ch4_grasp_cup.yaml
    overrides: *combined
  - label: ch4_place.nominal
    scenario: ../scenarios/ch4_place_cup.yaml
  - label: ch4_place.mass_p10
    scenario: ../scenarios/ch4_place_cup.yaml
    overrides: *mass_p10
  - label: ch4_place.mass_m10
    scenario: ../scenarios/ch4_place_cup.yaml
    overrides: *mass_m10
  - label: ch4_place.payload_2kg
    scenario: ../scenarios/ch4_place_cup.yaml
    overrides: *payload
  - label: ch4_place.friction
    scenario: ../scenarios/ch4_place_cup.yaml
    overrides: *friction
  - label: ch4_place.noise
    scenario: ../scenarios/ch4_place_cup.yaml
    overrides: *noise
  - label: ch4_place.combined
    scenario: ../scenarios/ch4_place_cup.yaml
    overrides: *combined
figures:
  - service.scenario.thesis.model_error:model_error_table
