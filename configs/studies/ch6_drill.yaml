# Thesis 6.2.1 (Fig. 6.3-6.4): drill teaching, 10 N along +x for 400 ms on a 2-D rotation hold.
# QP and DCTS task rows with τ_ext as printed (eq. 2.41a-2.43a, 6.4e).
#
#   .venv/bin/phri study run configs/studies/ch6_drill.yaml --out out/ch6_drill
name: ch6_drill
description: "Thesis 6.2.1: drill teaching push, OSC vs DCTS vs QP-MT vs QP-MD"
runs:
  - label: osc
    scenario: ../scenarios/ch6_drill.yaml
  - label: dcts
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: dcts, external_torque_in_tasks: true}}
  - label: qp_mt
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: qp_strict, external_torque_in_tasks: true, regularization: {kind: mt, torque_offset: gravity}}}
  - label: qp_md
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: qp_strict, external_torque_in_tasks: true, regularization: {kind: md, damping: 10.0}}}
figures:
  - service.scenario.thesis.ch6:drill_figures
