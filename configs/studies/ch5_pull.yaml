name: ch5_pull
description: Thesis Table 5.4 - three scripted pulls, TIMC against the fixed-stiffness time-indexed baseline
runs:
  - {label: timc, scenario: ../scenarios/ch5_pull_timc.yaml}
  - {label: baseline, scenario: ../scenarios/ch5_pull_baseline.yaml}
figures: ["service.scenario.thesis.ch5:table_5_4"]
