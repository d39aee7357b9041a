# Model-error study, framework core, ch. 3 (SJS joint limits): each scenario rerun with the simulated robot differing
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
#   .venv/bin/phri study run configs/studies/model_error_ch3.yaml --out out/model_error_ch3
name: model_error_ch3
description: "Model error (framework core, ch. 3 (SJS joint limits)): link masses +-10 %, 2 kg payload, friction, sensor noise"
runs:
  - label: ch3_circle.nominal
    scenario: ../scenarios/ch3_circle_sjs.yaml
  - label: ch3_circle.mass_p10
    scenario: ../scenarios/ch3_circle_sjs.yaml
    overrides: &mass_p10 {sim.mismatch: {mass_scale: 1.1, inertia_scale: 1.1}}
  - label: ch3_circle.mass_m10
    scenario: ../scenarios/ch3_circle_sjs.yaml
    overrides: &mass_m10 {sim.mismatch: {mass_scale: 0.9, inertia_scale: 0.9}}
  - label: ch3_circle.payload_2kg
    scenario: ../scenarios/ch3_circle_sjs.yaml
    overrides: &payload {sim.payload: {body: flange, mass: 2.0, com: [0.0, 0.0, 0.05], inertia: [0.003, 0.003, 0.002]}}
  - label: ch3_circle.friction
    scenario: ../scenarios/ch3_circle_sjs.yaml
    overrides: &friction {sim.friction: [2.0, 2.0, 1.2, 1.2, 0.8, 0.4, 0.4], sim.damping: 0.1}
  - label: ch3_circle.noise
    scenario: ../scenarios/ch3_circle_sjs.yaml
    overrides: &noise {sim.noise: {position_std: 5.0e-6, position_quantum: 1.0e-6, torque_std: 0.2, torque_quantum: 0.01}}
  - label: ch3_circle.combined
    scenario: ../scenarios/ch3_circle_sjs.yaml
    overrides: &combined {sim.mismatch: {mass_scale: 1.1, inertia_scale: 1.1}, sim.payload: {body: flange, mass: 2.0, com: [0.0, 0.0, 0.05], inertia: [0.003, 0.003, 0.002]}, sim.friction: [2.0, 2.0, 1.2, 1.2, 0.8, 0.4, 0.4], sim.damping: 0.1, sim.noise: {position_std: 5.0e-6, position_quantum: 1.0e-6, torque_std: 0.2, torque_quantum: 0.01}}
  - label: ch3_push.nominal
    scenario: ../scenarios/ch3_push_sjs.yaml
  - label: ch3_push.mass_p10
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides: *mass_p10
  - label: ch3_push.mass_m10
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides: *mass_m10
  - label: ch3_push.payload_2kg
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides: *payload
  - label: ch3_push.friction
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides: *friction
  - label: ch3_push.noise
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides: *noise
  - label: ch3_push.combined
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides: *combined
  - label: ch3_velocity.nominal
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
  - label: ch3_velocity.mass_p10
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
    overrides: *mass_p10
  - label: ch3_velocity.mass_m10
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
    overrides: *mass_m10
  - label: ch3_velocity.payload_2kg
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
    overrides: *payload
  - label: ch3_velocity.friction
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
    overrides: *friction
  - label: ch3_velocity.noise
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
    overrides: *noise
  - label: ch3_velocity.combined
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
    overrides: *combined
figures:
  - service.scenario.thesis.model_error:model_error_table
