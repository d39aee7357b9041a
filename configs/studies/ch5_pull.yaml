name: ch5_pull
description: Thesis Table 5.4 - three scripted pulls, TIMC (projectors and DCTS) against the fixed-stiffness time-indexed baseline
runs:
  - {label: timc, scenario: ../scenarios/ch5_pull_timc.yaml}
  - {label: timc_dcts, scenario: ../scenarios/ch5_pull_timc.yaml, overrides: {controller.solver: {kind: dcts}}}
  - {label: baseline, scenario: ../scenarios/ch5_pull_baseline.yaml}
figures: ["service.scenario.thesis.ch5:table_5_4"]
