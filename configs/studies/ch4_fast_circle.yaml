# Thesis 4.6.1, high speed (Fig. 4.7): the circle at 2.5133 rad/s with the joint limits of
# Table 4.1 and a push after ten seconds; the same with the elbow roof of Table 4.1 as well (its
# -0.06 m/s downward speed limit makes the fast circle impossible in this plane: the task gives
# way, the limits hold). fast_circle_figures writes Fig. 4.7 per run and
# fast_circle_metrics.{json,md}; summary writes ch4_fast_circle_summary.{json,md}.
#
#   .venv/bin/phri study run configs/studies/ch4_fast_circle.yaml --out out/ch4_fast_circle
name: ch4_fast_circle
description: "Thesis 4.6.1: circle at 2.51 rad/s with Table 4.1 limits and a push (Fig. 4.7)"
runs:
  - label: joints
    scenario: ../scenarios/ch4_fast_circle.yaml
  - label: with_roof
    scenario: ../scenarios/ch4_fast_circle.yaml
    overrides:
      controller.constraints:
        - kind: joint_limits
          name: joint_limits
          position_min: {deg: [-165, -115, -165, -115, -165, -115, -170]}
          position_max: {deg: [165, 115, 165, 115, 165, 115, 170]}
          velocity_max: {deg: [100, 120, 110, 130, 130, 180, 180]}
          acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
          braking_fraction: 0.9
        - kind: cartesian_wall
          name: elbow_roof
          frame: elbow
          axis: z
          max: 0.5
          velocity_max: 0.2
          velocity_min: -0.06
          acceleration_max: 0.2
          braking_fraction: 0.9
figures:
  - service.scenario.thesis.ch4:fast_circle_figures
  - service.scenario.thesis.ch4:summary
