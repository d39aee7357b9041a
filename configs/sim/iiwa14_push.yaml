# Simulated iiwa14 for a pHRI scenario: a person pushes the flange, the robot is not quite the
# URDF (heavier forearm, a 1.5 kg tool it does not compensate), with sensor noise and friction.
# Keys and units: drivers/mujoco_fri/config.py (SimConfig).
control_period: 0.001          # FRI send period [s]
physics_dt: 0.0005             # MuJoCo step [s]; control_period must be a multiple
integrator: implicitfast
joint_impedance:               # robot-side impedance in TORQUE mode (0, 0: pure torque)
  stiffness: 0.0
  damping: 0.0
hold:                          # the robot's own position hold when not commanded
  stiffness: [2000, 2000, 1000, 1000, 500, 300, 300]
  damping: [80, 80, 40, 40, 15, 8, 4]
payload:                       # NOT compensated by the robot
  body: flange
  mass: 1.5
  com: [0.0, 0.0, 0.06]
  inertia: [0.002, 0.002, 0.001]
mismatch:
  mass_scale: {iiwa_link_4: 1.1, iiwa_link_5: 1.1}
  inertia_scale: 1.05
friction: [0.5, 0.5, 0.3, 0.3, 0.2, 0.1, 0.1]   # [Nm]
damping: 0.05                                   # [Nm s/rad]
noise:
  position_std: 1.0e-6          # [rad]
  position_quantum: 1.0e-7
  torque_std: 0.05              # [Nm]
  torque_quantum: 0.01
ext_torque_filter_hz: 20.0
quality:
  window: 100
  excellent_max: 0.01
  good_max: 0.05
  fair_max: 0.2
  late_fraction: 0.5
  ready_cycles: 10
  idle_timeout: 0.1
position_guard: 0.05            # [rad]
brake:
  deceleration: {deg: 300}      # [rad/s²], here written in degrees
wrenches:
  - name: push
    body: flange
    point: [0.0, 0.0, 0.05]
    force: [0.0, 20.0, 0.0]     # world axes [N]
    t0: 1.0
    t1: 3.0
    ramp: 0.3
seed: 0
