# Thesis 4.6.1, first experiment (Fig. 4.3, 4.4, 4.5): the circle under the elbow roof with the
# strict hierarchy (augmented projectors), the same with joint limits only (Fig. 4.4 left), and
# the soft hierarchy (successive projectors, the SJS process of Fig. 3.7) with joint limits only as
# in the thesis's Fig. 4.5 comparison, plus the soft hierarchy with the roof as well.
# elbow_roof_figures writes Fig. 4.3-4.5 and elbow_roof_metrics.{json,md} (both RMS errors,
# strict_beats_soft); summary writes ch4_elbow_roof_summary.{json,md} (bounds of every run).
#
#   .venv/bin/phri study run configs/studies/ch4_elbow_roof.yaml --out out/ch4_elbow_roof
name: ch4_elbow_roof
description: "Thesis 4.6.1: elbow roof z <= 0.5 m, strict vs soft hierarchy (Table 4.1, Fig. 4.3-4.5)"
runs:
  - label: strict
    scenario: ../scenarios/ch4_elbow_roof.yaml
  - label: strict_joints
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides:
      controller.constraints:
        - &joint_limits
          kind: joint_limits
          name: joint_limits
          position_min: {deg: [-165, -115, -165, -115, -165, -115, -170]}
          position_max: {deg: [165, 115, 165, 115, 165, 115, 170]}
          velocity_max: {deg: [100, 120, 110, 130, 130, 180, 180]}
          acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
  - label: soft
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: {controller.solver.kind: successive, controller.constraints: [*joint_limits]}
  - label: soft_roof
    scenario: ../scenarios/ch4_elbow_roof.yaml
    overrides: {controller.solver.kind: successive}
figures:
  - service.scenario.thesis.ch4:elbow_roof_figures
  - service.scenario.thesis.ch4:summary
