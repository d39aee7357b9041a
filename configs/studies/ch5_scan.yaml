name: ch5_scan
description: Thesis Table 5.3 - TIMC scans without interaction on the smooth and the noisy phantom, augmented projectors with SJS and DCTS
runs:
  - {label: smooth, scenario: ../scenarios/ch5_scan_smooth.yaml}
  - {label: noisy, scenario: ../scenarios/ch5_scan_noisy.yaml}
  - {label: smooth_dcts, scenario: ../scenarios/ch5_scan_smooth.yaml, overrides: {controller.solver: {kind: dcts}}}
  - {label: noisy_dcts, scenario: ../scenarios/ch5_scan_noisy.yaml, overrides: {controller.solver: {kind: dcts}}}
figures: ["service.scenario.thesis.ch5:table_5_3"]
