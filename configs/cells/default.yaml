# The default cell: one LBR iiwa 14 (MuJoCo, FRI semantics) and its controller on this machine,
# talking over Zenoh on loopback, plus the Rerun monitor (an .rrd file when no display exists).
#   phri up configs/cells/default.yaml                    # realtime, Ctrl-C stops it cleanly
#   phri up configs/cells/default.yaml --mode lockstep    # deterministic, as fast as it computes
#   phri status configs/cells/default.yaml                # every process's status
name: cell
timing:
  mode: realtime
  reply_window: 0.8       # the driver waits 0.8 ms for each command
  stale_timeout: 0.02     # the controller reports a state gap longer than 20 ms
  heartbeat_period: 0.02
  heartbeat_timeout: 0.25
bus:
  connect_timeout_ms: 1000
robots:
  - name: iiwa
    scenario: ../scenarios/demo_posture_push.yaml
    # Placement (measured with tools/bench_cell.py on a 2-vCPU VM): driver and controller on the
    # same CPU under SCHED_FIFO. They take turns within a cycle (state -> compute -> reply ->
    # physics step), so one CPU suffices, and each hand-off is a switch on that CPU instead of a
    # wake-up of an idle vCPU (~100 µs more per hop on a VM). SCHED_FIFO keeps other work off
    # them; without the privilege the processes warn and run normally (realtime mode only).
    # With a controller that computes more than ~half a period, split them: cpu [0] / [1].
    driver:
      listen: [tcp/127.0.0.1:7447]
      cpu: [0]
      rt_priority: 10
    controller:
      listen: [tcp/127.0.0.1:7448]
      cpu: [0]
      rt_priority: 10
    diag_every: 10        # diagnostics at 100 Hz
    truth_every: 10       # ground truth at 100 Hz (evaluation only)
monitor:
  enabled: true
  process:
    listen: [tcp/127.0.0.1:7449]
  output: auto
  rrd: out/cell/cell.rrd
  rate_hz: 100
