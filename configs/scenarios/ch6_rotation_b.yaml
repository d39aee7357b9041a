# Thesis 6.2.1, first simulation (Fig. 6.1-6.2), second start posture: the same task as
# ch6_rotation.yaml (two rotational coordinates of the tool, rotate 15° about world x holding y,
# K = 100 1/s², D = 20 1/s) from another tool-down posture.
#
# Why a second posture: at rest the ratio of QP-MD's to OSC's acceleration energy (eq. 6.3) is a
# property of the posture alone, E_MD / E_OSC = rᵀ J⁺ᵀ M J⁺ r / rᵀ Λ r for the task command r
# (J⁺ Euclidean, Λ = (J M⁻¹ Jᵀ)⁻¹), independent of the gains and the duration (both scale r). The
# thesis does not give its start posture. From ch6_rotation.yaml's start the ratio is 13.2; over
# 500 random postures its median is 58 (5 %-95 %: 10-275). This posture gives 53 at rest, the
# thesis's "about fifty times". The target is R_x(15°) R_0 at this start (quaternion written out;
# tests/scenario/test_ch6_solvers.py recomputes it).
name: ch6_rotation_b
description: "Thesis 6.2.1: 2-D rotation task from a second posture (QP-MD/OSC energy ratio near 50 at rest)"
robot: ../robots/iiwa14/robot.yaml
duration: 3.0
initial:
  q: {deg: [-16, 43, 12, -101, -8, 57, 18]}
sim:
  control_period: 0.001
  physics_dt: 0.0005
controller:
  solver: {kind: augmented}
  tasks:
    - kind: orientation
      name: rotation
      frame: tcp
      axes: [x, y]
      stiffness: 100.0
      damping: 20.0
      quaternion_wxyz: [0.19237868, -0.13143155, -0.9638069, -0.12958565]
