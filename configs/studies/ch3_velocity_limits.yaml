# Thesis ch. 3.4.2 (Fig. 3.12): the circle r = 0.35 m at 0.314 rad/s with the reduced velocity
# limits of Table 3.2, SJS. `velocity_limits_figure` writes Fig. 3.12 (joint positions and
# velocities against their limits) and velocity_limits_metrics.{md,json}.
#
#   .venv/bin/phri study run configs/studies/ch3_velocity_limits.yaml --out out/ch3_velocity_limits
name: ch3_velocity_limits
description: "Thesis 3.4.2: SJS on the circle with Table 3.2 velocity limits"
runs:
  - label: sjs
    scenario: ../scenarios/ch3_velocity_circle_sjs.yaml
figures:
  - service.scenario.thesis.ch3:velocity_limits_figure
