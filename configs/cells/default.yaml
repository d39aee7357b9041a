# The default cell: one LBR iiwa 14 (MuJoCo, FRI semantics) and its controller on this machine,
# talking over Zenoh on loopback, plus the Rerun monitor (an .rrd file when no display exists).
#   phri up configs/cells/default.yaml                    # realtime, Ctrl-C stops it cleanly
#   phri up configs/cells/default.yaml --mode lockstep    # deterministic, as fast as it computes
#   phri status configs/cells/default.yaml                # every process's status
#   sudo phri host --tune                                 # a VM host: idle vCPUs poll 1 ms before halting
#                                                         # (docs/host.md; --restore puts it back)
name: cell
timing:
  mode: realtime
  reply_window: 0.8       # the driver waits 0.8 ms for each command
  stale_timeout: 0.02     # the controller reports a state gap longer than 20 ms
  heartbeat_period: 0.02
  heartbeat_timeout: 0.25
  spin: 0.0004            # the driver polls 0.4 ms for the reply, then blocks (a SCHED_FIFO process that
                          # polls nearly all the time is stalled by the kernel's real-time throttling)
  spin_lead: 0.0003       # the controller polls from 0.3 ms before each state is due, sleeps otherwise
bus:
  connect_timeout_ms: 1000
  lowlatency: true        # Zenoh's low-latency transport (every process of the cell reads this file)
robots:
  - name: iiwa
    scenario: ../scenarios/demo_posture_push.yaml
    # Placement (measured with tools/bench_cell.py on the 2-vCPU VM, see configs/cells/README.md):
    # driver and controller on CPUs of their own under SCHED_FIFO (other work cannot preempt
    # them; without the privilege they warn and run normally). Sharing one CPU makes each hand-off
    # cheap but runs the controller with caches the driver just used (its compute 2-2.5x slower);
    # a controller that sleeps between states also computes ~20-40 % slower than a polling one,
    # hence the short poll before each state (timing.spin_lead) — a SCHED_FIFO process must not
    # poll all the time (the kernel's real-time throttling stalls it for 50 ms every second).
    driver:
      listen: [tcp/127.0.0.1:7447]
      cpu: [0]
      rt_priority: 10
    controller:
      listen: [tcp/127.0.0.1:7448]
      cpu: [1]
      rt_priority: 10
    diag_every: 10        # diagnostics at 100 Hz
    truth_every: 10       # ground truth at 100 Hz (evaluation only)
monitor:
  enabled: true
  process:
    listen: [tcp/127.0.0.1:7449]
    cpu: [0]              # beside the driver: the controller's CPU keeps its caches (60 s soaks on
                          # the 2-vCPU VM: 1.1-1.3 % late or missed against 2.4-2.5 % unpinned)
  output: auto
  rrd: out/cell/cell.rrd
  rate_hz: 100
