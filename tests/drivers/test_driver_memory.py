"""The driver's per-cycle Python work keeps its memory flat over a long run.

The robot runs in-process the way the driver runs it (`drivers.mujoco_fri_node`): the state
encoded every cycle, the command through the wire's encoder and decoder, the session started and
restarted as ``auto_command`` does (acknowledging each safety stop), ground truth encoded every
10 cycles. The client is a rough one: a burst of late replies every `_PERIOD` cycles ends the
session (quality FAIR, STOP1, braking, brakes locked, restart), and a stale copy of the previous
reply arrives every cycle (rejected), so the robot logs events all the time. Python's traced
memory (`tracemalloc`) must then stay flat between a quarter of the run and its end: the robot's
events are bounded (`MAX_EVENTS`), nothing else may grow per cycle or per event.
"""

from __future__ import annotations

import gc
import math
import tracemalloc

import numpy as np
from mjfri_helpers import Q_TEST

from drivers.fri import CommandMessage, SafetyState, SessionState
from drivers.fri.wire import CommandDecoder, CommandEncoder, MonitoringEncoder
from drivers.mujoco_fri import MujocoFriRobot, SimConfig
from drivers.mujoco_fri.robot import MAX_EVENTS
from drivers.mujoco_fri_node import TruthEncoder
from service.config.robot import RobotConfig

_CYCLES = 8000
_PERIOD = 150
"""A burst of late replies every this many cycles [cycles] (the session ends each time)."""
_BURST = 7
"""Late replies per burst: 7 of the quality window's 100 make it FAIR (> 5 %)."""
_GROWTH_BOUND = 32 * 1024
"""Traced growth allowed between cycle N/4 and N [bytes]: string lengths of the kept events vary."""


def _run(robot: MujocoFriRobot, cycles: int, marks: tuple[int, ...]) -> dict[int, int]:
    """Run ``cycles`` driver-like cycles; traced memory [bytes] after the cycles in ``marks``."""
    n = robot.n
    state_enc = MonitoringEncoder(n, 1)
    cmd_enc = CommandEncoder(n, 1)
    cmd_dec = CommandDecoder(n, 1)
    truth_enc = TruthEncoder(1, n)
    late = 0.9 * robot.dt  # beyond the default late_fraction (0.5) of the period
    zero = np.zeros(n)
    q_cmd = np.zeros(n)
    stale: CommandMessage | None = None
    traced: dict[int, int] = {}
    for k in range(1, cycles + 1):
        msg = robot.monitoring()
        if msg.session_state == SessionState.MONITORING_READY:
            if robot.safety_state != SafetyState.NORMAL:
                robot.clear_stop()
            robot.request_commanding()
        state_enc.encode(msg)
        np.clip(msg.measured_position, robot.q_min, robot.q_max, out=q_cmd)
        cmd = cmd_dec.decode(bytes(cmd_enc.encode(msg.seq, q_cmd, zero)))  # a reused message
        robot.command(cmd, latency=late if k % _PERIOD < _BURST else 0.0)
        if stale is not None:
            robot.command(stale, latency=math.inf)  # last cycle's reply again: rejected, an event
        stale = CommandMessage(seq=cmd.seq, joint_position=cmd.joint_position.copy(), torque=zero)
        robot.step()
        if k % 10 == 0:
            bytes(truth_enc.encode(robot, robot.seq))
        if k in marks:
            gc.collect()
            traced[k] = tracemalloc.get_traced_memory()[0]
    return traced


def test_driver_cycle_memory_flat_with_session_restarts(robot_cfg: RobotConfig) -> None:
    sim = SimConfig(wrenches=[{"name": "push", "body": "flange", "force": [0.0, 0.0, -5.0], "t0": 0.0}])
    robot = MujocoFriRobot(robot_cfg, sim)
    robot.reset(Q_TEST[0])
    robot.connect()
    quarter = _CYCLES // 4
    gc.collect()
    tracemalloc.start(1)
    try:
        traced = _run(robot, _CYCLES, (quarter, _CYCLES))
    finally:
        tracemalloc.stop()
    growth = traced[_CYCLES] - traced[quarter]
    c = robot.counters
    print(f"\ntraced {traced[quarter]} -> {traced[_CYCLES]} B between cycle {quarter} and {_CYCLES}: "
          f"{growth / (_CYCLES - quarter):+.2f} B/cycle; {c['stops']} stops, "
          f"{c['rejected_seq']} stale replies rejected, {c['events_dropped']} events dropped")
    assert growth < _GROWTH_BOUND, f"traced Python memory grew {growth} B in {_CYCLES - quarter} cycles"
    # The run did what it is for: the session restarted throughout and the events hit their bound.
    assert c["stops"] >= _CYCLES // _PERIOD - 2
    assert c["rejected_seq"] >= _CYCLES - 1
    assert len(robot.events) == MAX_EVENTS
    assert c["events_dropped"] > 0
    assert robot.events[-1][0] >= robot.t - 2 * robot.dt  # the newest are kept, oldest first
    assert all(a[0] <= b[0] for a, b in zip(robot.events, robot.events[1:], strict=False))


def test_events_keep_the_most_recent(robot_cfg: RobotConfig) -> None:
    robot = MujocoFriRobot(robot_cfg, SimConfig())
    robot.reset(Q_TEST[0])
    robot.connect()
    for k in range(MAX_EVENTS + 25):
        robot.command(CommandMessage(seq=-1 - k, joint_position=Q_TEST[0], torque=np.zeros(robot.n)))
    assert len(robot.events) == MAX_EVENTS
    assert robot.counters["events_dropped"] == 25 + 1  # the connect event went first
    assert robot.events[0][2] == "seq: got -26, expected 0"
    assert robot.events[-1][2] == f"seq: got {-MAX_EVENTS - 25}, expected 0"
