# Thesis 6.2.1 (Fig. 6.5-6.8, Table 6.2): the octagon star with Table 6.1 limits, the projector
# solver of ch. 4.2 (no 100 Nm clipping: no solver or controller option does it, see the
# scenario) against DCTS with torque rows at ±100 Nm.
#
#   .venv/bin/phri study run configs/studies/ch6_octagon.yaml --out out/ch6_octagon
name: ch6_octagon
description: "Thesis 6.2.1: octagon star, projector (SJS) vs DCTS with ±100 Nm"
runs:
  - label: projector
    scenario: ../scenarios/ch6_octagon.yaml
  - label: dcts
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {controller.solver: {kind: dcts, torque_max: 100.0}}
figures:
  - service.scenario.thesis.ch6:octagon_figures
