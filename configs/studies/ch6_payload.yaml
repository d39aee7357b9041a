# Thesis 6.2.2 (Fig. 6.9-6.10): unmodelled 4.1 kg piece, 2-D rotation hold K = 1000, D = 63.
# The piece as its weight (seen by the external torque estimate, as on the LBR), and the `*_payload`
# runs with the piece as a body in the simulation (mass and inertia; invisible to the simulated
# estimate, see configs/scenarios/ch6_payload.yaml).
#
#   .venv/bin/phri study run configs/studies/ch6_payload.yaml --out out/ch6_payload
name: ch6_payload
description: "Thesis 6.2.2: unmodelled payload, OSC vs DCTS vs QP-MD vs QP-MT"
runs:
  - label: osc
    scenario: ../scenarios/ch6_payload.yaml
  - label: dcts
    scenario: ../scenarios/ch6_payload.yaml
    overrides: {controller.solver: {kind: dcts, external_torque_in_tasks: true}}
  - label: qp_md
    scenario: ../scenarios/ch6_payload.yaml
    overrides: {controller.solver: {kind: qp_strict, external_torque_in_tasks: true, regularization: {kind: md, damping: 10.0}}}
  - label: qp_mt
    scenario: ../scenarios/ch6_payload.yaml
    overrides: {controller.solver: {kind: qp_strict, external_torque_in_tasks: true, regularization: {kind: mt, torque_offset: gravity}}}
  - label: osc_payload
    scenario: ../scenarios/ch6_payload.yaml
    overrides: {sim.wrenches: [], sim.payload: {body: flange, mass: 4.1, com: [0, 0, 0.05], inertia: [0.0068, 0.0068, 0.0068]}}
  - label: dcts_payload
    scenario: ../scenarios/ch6_payload.yaml
    overrides: {sim.wrenches: [], sim.payload: {body: flange, mass: 4.1, com: [0, 0, 0.05], inertia: [0.0068, 0.0068, 0.0068]}, controller.solver: {kind: dcts, external_torque_in_tasks: true}}
  - label: qp_md_payload
    scenario: ../scenarios/ch6_payload.yaml
    overrides: {sim.wrenches: [], sim.payload: {body: flange, mass: 4.1, com: [0, 0, 0.05], inertia: [0.0068, 0.0068, 0.0068]}, controller.solver: {kind: qp_strict, external_torque_in_tasks: true, regularization: {kind: md, damping: 10.0}}}
figures:
  - service.scenario.thesis.ch6:payload_figures
