# Thesis 6.2.1 (Fig. 6.5-6.8, Table 6.2): the octagon star with Table 6.1 limits. The thesis's
# baseline is `projector_clip`: the projector solver of ch. 4.2 (augmented projectors + SJS on the
# joint limits) whose total torque is clipped naively at ±100 Nm (`torque_clip`); `projector` is
# the same solver without clipping (reference); `dcts` has the torque rows τ ∈ [-100, 100] Nm
# inside the QP (eq. 6.5c).
#
#   .venv/bin/phri study run configs/studies/ch6_octagon.yaml --out out/ch6_octagon
name: ch6_octagon
description: "Thesis 6.2.1: octagon star, projector (SJS) with naive ±100 Nm clipping vs DCTS with ±100 Nm"
runs:
  - label: projector_clip
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {controller.solver: {kind: augmented, torque_clip: 100.0}}
  - label: projector
    scenario: ../scenarios/ch6_octagon.yaml
  - label: dcts
    scenario: ../scenarios/ch6_octagon.yaml
    overrides: {controller.solver: {kind: dcts, torque_max: 100.0}}
figures:
  - service.scenario.thesis.ch6:octagon_figures
