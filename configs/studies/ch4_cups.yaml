# Thesis 4.6.2 (Fig. 4.10, 4.11; Table 4.3): grasping and placing a cup, each from ten random
# initial configurations (initial.random drawn from the seed). cup_figures writes the paths,
# plane velocities, angles and one case per experiment and cup_endings.{json,md} (every place
# start must end in the zone with a tilt <= 25 deg); summary writes ch4_cups_summary.{json,md}.
#
#   .venv/bin/phri study run configs/studies/ch4_cups.yaml --out out/ch4_cups
name: ch4_cups
description: "Thesis 4.6.2: grasp and place a cup from ten random starts each (Table 4.3)"
runs:
  - label: grasp
    scenario: ../scenarios/ch4_grasp_cup.yaml
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  - label: place
    scenario: ../scenarios/ch4_place_cup.yaml
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
figures:
  - service.scenario.thesis.ch4:cup_figures
  - service.scenario.thesis.ch4:summary
