# Model-error study, DCTS, ch. 6: each scenario rerun with the simulated robot differing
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
# The octagon starts from the thesis's q_ini, 2.5 deg beyond the Table 6.1 limits of joints 2 and 6:
# the table counts joint position excess beyond the start's. The rotation scenario has no limits
# (the thesis's 2-D orientation task alone): its rows measure the hardware limits only.
#
#   .venv/bin/phri study run configs/studies/model_error_ch6.yaml --out out/model_error_ch6
name: model_error_ch6
description: "Model error (DCTS, ch. 6): link masses +-10 %, 2 kg payload, friction, sensor noise"
runs:
  - label: ch6_octagon_dcts.nominal
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {controller.solver: {kind: dcts, torque_max: 100.0}}
  - label: ch6_octagon_dcts.mass_p10
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {<<: &mass_p10 {sim.mismatch: {mass_scale: 1.1, inertia_scale: 1.1}}, controller.solver: {kind: dcts, torque_max: 100.0}}
  - label: ch6_octagon_dcts.mass_m10
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {<<: &mass_m10 {sim.mismatch: {mass_scale: 0.9, inertia_scale: 0.9}}, controller.solver: {kind: dcts, torque_max: 100.0}}
  - label: ch6_octagon_dcts.payload_2kg
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {<<: &payload {sim.payload: {body: flange, mass: 2.0, com: [0.0, 0.0, 0.05], inertia: [0.003, 0.003, 0.002]}}, controller.solver: {kind: dcts, torque_max: 100.0}}
  - label: ch6_octagon_dcts.friction
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {<<: &friction {sim.friction: [2.0, 2.0, 1.2, 1.2, 0.8, 0.4, 0.4], sim.damping: 0.1}, controller.solver: {kind: dcts, torque_max: 100.0}}
  - label: ch6_octagon_dcts.noise
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {<<: &noise {sim.noise: {position_std: 5.0e-6, position_quantum: 1.0e-6, torque_std: 0.2, torque_quantum: 0.01}}, controller.solver: {kind: dcts, torque_max: 100.0}}
  - label: ch6_octagon_dcts.combined
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {<<: &combined {sim.mismatch: {mass_scale: 1.1, inertia_scale: 1.1}, sim.payload: {body: flange, mass: 2.0, com: [0.0, 0.0, 0.05], inertia: [0.003, 0.003, 0.002]}, sim.friction: [2.0, 2.0, 1.2, 1.2, 0.8, 0.4, 0.4], sim.damping: 0.1, sim.noise: {position_std: 5.0e-6, position_quantum: 1.0e-6, torque_std: 0.2, torque_quantum: 0.01}}, controller.solver: {kind: dcts, torque_max: 100.0}}
  - label: ch6_rotation_dcts.nominal
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {controller.solver: {kind: dcts}}
  - label: ch6_rotation_dcts.mass_p10
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {<<: *mass_p10, controller.solver: {kind: dcts}}
  - label: ch6_rotation_dcts.mass_m10
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {<<: *mass_m10, controller.solver: {kind: dcts}}
  - label: ch6_rotation_dcts.payload_2kg
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {<<: *payload, controller.solver: {kind: dcts}}
  - label: ch6_rotation_dcts.friction
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {<<: *friction, controller.solver: {kind: dcts}}
  - label: ch6_rotation_dcts.noise
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {<<: *noise, controller.solver: {kind: dcts}}
  - label: ch6_rotation_dcts.combined
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {<<: *combined, controller.solver: {kind: dcts}}
figures:
  - service.scenario.thesis.model_error:model_error_table
