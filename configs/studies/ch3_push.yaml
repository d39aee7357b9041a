# Thesis ch. 3.4.2 / Fig. 3.13: a person pushes the joints towards their limits (scripted pushes of
# ch3_push_sjs.yaml). SJS as configured (the robot's 20 Hz filtered external torque estimate,
# 1 s push ramps); the same pushes with the classic FIRAS field instead (η = 3, critical zone
# 10°, as ch3_circle_firas.yaml); SJS with an unfiltered estimate and with pushes ramped in 0.3 s
# (how well the external torque is known matters: SJS holds a saturated joint against the
# *estimated* τ_ext, eq. 3.19). `push_figure` writes Fig. 3.13 per run and
# push_metrics.{md,json}.
#
#   .venv/bin/phri study run configs/studies/ch3_push.yaml --out out/ch3_push
name: ch3_push
description: "Thesis 3.4.2 / Fig. 3.13: pushes towards the joint limits, SJS vs FIRAS"
runs:
  - label: sjs
    scenario: ../scenarios/ch3_push_sjs.yaml
  - label: firas
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides:
      controller.constraints: []
      controller.solver:
        kind: firas
        hierarchy: {kind: successive}
        position_min: {deg: [-170, -120, -170, -120, -170, -120, -175]}
        position_max: {deg: [170, 120, 170, 120, 170, 120, 175]}
        critical_distance: {deg: 10}
        eta: 3.0
  - label: sjs_unfiltered_estimate
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides: {sim.ext_torque_filter_hz: 0.0}
  - label: sjs_fast_pushes
    scenario: ../scenarios/ch3_push_sjs.yaml
    overrides:
      sim.wrenches[0].ramp: 0.3
      sim.wrenches[1].ramp: 0.3
      sim.wrenches[2].ramp: 0.3
      sim.wrenches[3].ramp: 0.3
      sim.wrenches[4].ramp: 0.3
figures:
  - service.scenario.thesis.ch3:push_figure
