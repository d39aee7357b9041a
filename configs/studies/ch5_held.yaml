name: ch5_held
description: Thesis 5.2.2 aspect 3 - pulled out and held still 1 s or 5 s by a scripted hand, then released
runs:
  - {label: held_1s, scenario: ../scenarios/ch5_held_1s.yaml}
  - {label: held_5s, scenario: ../scenarios/ch5_held_5s.yaml}
figures: ["service.scenario.thesis.ch5:table_5_4"]
