# Thesis 6.2.1 (Fig. 6.1-6.2): the 2-D rotation task solved by OSC (augmented projector and DCTS,
# no limits: the same torque) and by the strict QP hierarchy (eq. 2.42) with the regularisations
# QP-MT (‖τ - g‖: the overlay torque the FRI robot receives on top of its gravity compensation;
# qp_mt_total: ‖τ‖ with gravity) and QP-MD (‖q̈ + D q̇‖, D = 10 1/s). The `*_b` runs repeat OSC,
# QP-MT and QP-MD from a second start posture (configs/scenarios/ch6_rotation_b.yaml): the ratio of
# the acceleration energies is set by the posture (13 from the first start, about 50 from the
# second); the summary gives the closed-form ratio at rest beside the measured ones.
#
#   .venv/bin/phri study run configs/studies/ch6_rotation.yaml --out out/ch6_rotation
name: ch6_rotation
description: "Thesis 6.2.1: 2-D rotation task, OSC vs DCTS vs QP-MT vs QP-MD"
runs:
  - label: osc
    scenario: ../scenarios/ch6_rotation.yaml
  - label: dcts
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {controller.solver: {kind: dcts}}
  - label: qp_mt
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {controller.solver: {kind: qp_strict, regularization: {kind: mt, torque_offset: gravity}}}
  - label: qp_mt_total
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {controller.solver: {kind: qp_strict, regularization: {kind: mt, torque_offset: none}}}
  - label: qp_md
    scenario: ../scenarios/ch6_rotation.yaml
    overrides: {controller.solver: {kind: qp_strict, regularization: {kind: md, damping: 10.0}}}
  - label: osc_b
    scenario: ../scenarios/ch6_rotation_b.yaml
  - label: qp_mt_b
    scenario: ../scenarios/ch6_rotation_b.yaml
    overrides: {controller.solver: {kind: qp_strict, regularization: {kind: mt, torque_offset: gravity}}}
  - label: qp_md_b
    scenario: ../scenarios/ch6_rotation_b.yaml
    overrides: {controller.solver: {kind: qp_strict, regularization: {kind: md, damping: 10.0}}}
figures:
  - service.scenario.thesis.ch6:rotation_figures
