# Thesis 6.2.1 (Fig. 6.3-6.4): drill teaching, 10 N along +x for 400 ms on a 2-D rotation hold.
#
# The four thesis runs (osc, dcts, qp_mt, qp_md) leave the push out of the task rows, as OSC
# does (eq. 2.12 without the f_ext measurement): the push then disturbs the orientation alike
# for every solver, as the thesis reports ("the force disturbs the end effector making it to
# lose its desired orientation"; the task error of OSC and QP-MD "behaves similarly"), and DCTS
# equals OSC while no limit binds. The *_ext runs use the task rows with τ_ext as printed
# (eq. 2.41a-2.43a, 6.4e): they hold the orientation against the push (eq. 2.9 with Λ_d = I)
# and are drawn beside OSC in fig_6_3_ext.png / fig_6_4_ext.png.
#
#   .venv/bin/phri study run configs/studies/ch6_drill.yaml --out out/ch6_drill
name: ch6_drill
description: "Thesis 6.2.1: drill teaching push, OSC vs DCTS vs QP-MT vs QP-MD"
runs:
  - label: osc
    scenario: ../scenarios/ch6_drill.yaml
  - label: dcts
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: dcts}}
  - label: qp_mt
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: qp_strict, regularization: {kind: mt, torque_offset: gravity}}}
  - label: qp_md
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: qp_strict, regularization: {kind: md, damping: 10.0}}}
  - label: dcts_ext
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: dcts, external_torque_in_tasks: true}}
  - label: qp_mt_ext
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: qp_strict, external_torque_in_tasks: true, regularization: {kind: mt, torque_offset: gravity}}}
  - label: qp_md_ext
    scenario: ../scenarios/ch6_drill.yaml
    overrides: {controller.solver: {kind: qp_strict, external_torque_in_tasks: true, regularization: {kind: md, damping: 10.0}}}
figures:
  - service.scenario.thesis.ch6:drill_figures
