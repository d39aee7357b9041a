# Thesis 4.6.1, pHRI with a conflict (Table 4.2, Fig. 4.6): the circle against y_EE <= 0.2 m with
# the elbow roof and the joint limits, under the scripted pushes of ch4_y_limit_push.yaml; the same
# without pushes; and a sharp push (50 ms ramp) with the robot's usual 20 Hz filtered external
# torque estimate: while the estimate lags, the push gets a few millimetres past the wall, then
# the saturation rows hold and return the arm to it. y_limit_figures writes Fig. 4.6 per run and
# y_limit_metrics.{json,md} (conflict and recovery measures); summary writes
# ch4_y_limit_summary.{json,md}. The push_through run crosses the wall on purpose: its wall bound
# is not a must-show.
#
#   .venv/bin/phri study run configs/studies/ch4_y_limit.yaml --out out/ch4_y_limit
name: ch4_y_limit
description: "Thesis 4.6.1: circle vs y_EE <= 0.2 m conflict under pushes (Tables 4.1, 4.2, Fig. 4.6)"
runs:
  - label: pushes
    scenario: ../scenarios/ch4_y_limit_push.yaml
  - label: no_push
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides: {sim.wrenches: []}
  - label: push_through
    scenario: ../scenarios/ch4_y_limit_push.yaml
    overrides:
      duration: 9.0
      sim.ext_torque_filter_hz: 20.0
      sim.wrenches:
        - {name: push_past_wall, body: iiwa_link_5, force: [0.0, 30.0, 0.0], t0: 6.0, t1: 6.6, ramp: 0.05}
figures:
  - service.scenario.thesis.ch4:y_limit_figures
  - service.scenario.thesis.ch4:summary
