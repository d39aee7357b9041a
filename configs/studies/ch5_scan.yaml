name: ch5_scan
description: Thesis Table 5.3 - TIMC scans without interaction on the smooth and the noisy phantom
runs:
  - {label: smooth, scenario: ../scenarios/ch5_scan_smooth.yaml}
  - {label: noisy, scenario: ../scenarios/ch5_scan_noisy.yaml}
figures: ["service.scenario.thesis.ch5:table_5_3"]
