# Thesis 4.6.3 as a cell: two LBR iiwa 14 (bases 0.7 m apart along y), each with its MuJoCo
# driver and controller, and the geometry process publishing robot 1's critical points against
# robot 2 (FCL capsules). Only robot 1 avoids. Lockstep by default (deterministic; the
# controllers wait for the geometry cycle of their state's counter).
#   phri up configs/cells/two_iiwa.yaml
#   phri up configs/cells/two_iiwa.yaml --mode realtime
# With `motion: own` under r2, robot 2's driver runs its controller itself (a second robot as
# obstacle on its own motion): four processes instead of five, the same trajectories in lockstep
# (tests/cell/test_own_motion.py), and the arrangement in which the geometry process holds its
# cycle time in realtime on two vCPUs. Robot 1 then commands only about 5 % of the time there: its
# replies are too slow for the CPUs it shares (docs/performance.md). Use lockstep on such a host.
name: two
timing:
  mode: lockstep
  stale_timeout: 0.02
  heartbeat_period: 0.02
  # Lockstep under load: a controller waiting for the critical points of its state's counter
  # (at most lockstep_timeout / 2 = 1 s) does not beat; the drivers must not take that for a stall.
  heartbeat_timeout: 1.5
bus:
  connect_timeout_ms: 1000
robots:
  - name: r1
    scenario: two_iiwa/r1.yaml
    driver: {listen: [tcp/127.0.0.1:7461]}
    controller: {listen: [tcp/127.0.0.1:7462]}
  - name: r2
    scenario: two_iiwa/r2.yaml
    driver: {listen: [tcp/127.0.0.1:7463]}
    controller: {listen: [tcp/127.0.0.1:7464]}
geometry:
  scene: two_iiwa/scene.yaml
  rate_hz: 1000
  process: {listen: [tcp/127.0.0.1:7465]}
monitor:
  enabled: false
  process: {listen: [tcp/127.0.0.1:7466]}
