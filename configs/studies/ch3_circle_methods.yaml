# Thesis ch. 3.4.1 (Fig. 3.8 / 3.9): the circle with Table 3.1 joint limits at δt = 5 ms, once per
# method. The same start, circle and stack (successive projectors, eq. 3.20) for every run; FIRAS
# also with η = 1 and η = 10 to show how its behaviour depends on the gain. `circle_comparison`
# writes Fig. 3.8, Fig. 3.9 and the metric table (circle_methods_metrics.{md,json}: peak torque
# rate, torque RMS above 2 Hz, velocity reversals, limit excess against the SJS limits).
#
#   .venv/bin/phri study run configs/studies/ch3_circle_methods.yaml --out out/ch3_circle_methods
name: ch3_circle_methods
description: "Thesis 3.4.1: FIRAS vs variable-gain FIRAS vs SJS on the circle with Table 3.1 limits"
runs:
  - label: firas
    scenario: ../scenarios/ch3_circle_firas.yaml
  - label: firas_variable
    scenario: ../scenarios/ch3_circle_firas_variable.yaml
  - label: sjs
    scenario: ../scenarios/ch3_circle_sjs.yaml
  - label: firas_eta1
    scenario: ../scenarios/ch3_circle_firas.yaml
    overrides: {controller.solver.eta: 1.0}
  - label: firas_eta10
    scenario: ../scenarios/ch3_circle_firas.yaml
    overrides: {controller.solver.eta: 10.0}
figures:
  - service.scenario.thesis.ch3:circle_comparison
