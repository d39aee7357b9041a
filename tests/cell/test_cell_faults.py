"""Fault behaviour across real processes: a killed, stalled or restarted controller or driver."""

import os
import signal
import struct
import time

import numpy as np
import pytest
import yaml
from cell_helpers import client, endpoints, processes, wait_for, write_cell

from drivers.fri.protocol import CommandMessage
from drivers.fri.wire import encode_command
from service.bus.heartbeat import PeerState, PeerWatch
from service.bus.keys import ProcessKeys
from service.bus.presence import query_status
from service.config.robot import load_robot_config

ROBOT = load_robot_config(os.path.join(os.path.dirname(__file__), "../../configs/robots/iiwa14/robot.yaml"))
Q_MIN = np.array(ROBOT.limits.position_min)
Q_MAX = np.array(ROBOT.limits.position_max)
ACTIVE, STOP1 = 4.0, 2.0


def _cpus(mode):
    """The recommended placement (configs/cells/README.md): realtime on one CPU under SCHED_FIFO
    (a warning and normal scheduling without the privilege), lockstep on one CPU each."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return {}, {}
    if mode == "realtime":
        return {"cpu": [cpus[0]], "rt_priority": 10}, {"cpu": [cpus[0]], "rt_priority": 10}
    return {"cpu": [cpus[0]]}, {"cpu": [cpus[1]]}


MODES = [
    "lockstep",
    # realtime needs the machine to itself (1 ms deadlines); run with -m long
    pytest.param("realtime", marks=pytest.mark.long),
]


def _cell(tmp_path, mode):
    drv_cpu, ctl_cpu = _cpus(mode)
    cell = write_cell(tmp_path, mode=mode)
    data = yaml.safe_load(cell.read_text())
    data["robots"][0]["driver"].update(drv_cpu)
    data["robots"][0]["controller"].update(ctl_cpu)
    cell.write_text(yaml.safe_dump(data, sort_keys=False))
    return cell


def _status(s, who):
    return query_status(s, f"cell/iiwa/{who}/status", timeout=0.5).get(f"cell/iiwa/{who}/status")


def _driver_commanding(s, min_cycles=0):
    def pred():
        st = _status(s, "driver")
        ok = st and st["session_state"] == "COMMANDING_ACTIVE" and st["commanding_cycles"] >= min_cycles
        return st if ok else None
    return pred


def _driver_locked(s):
    def pred():
        st = _status(s, "driver")
        return st if st and st["drive"] == "LOCKED" else None
    return pred


@pytest.mark.parametrize("mode", MODES)
def test_killed_controller_ends_session_in_stop1_and_a_new_one_starts(tmp_path, mode):
    cell = _cell(tmp_path, mode)
    eps = endpoints(cell)
    record = tmp_path / "series.npz"
    with processes() as start, client(eps["driver"], eps["controller"]) as s:
        drv = start("driver", ["driver", str(cell), "--cycles", "60000", "--record", str(record)], tmp_path)
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        # mid-motion: the posture step is under way (it takes about a second to settle)
        assert wait_for(_driver_commanding(s, 150), timeout=60), drv.log() + ctl.log()
        t_kill = time.perf_counter()  # CLOCK_MONOTONIC: the driver's record uses the same clock
        ctl.signal(signal.SIGKILL)
        ctl.wait(timeout=10)
        at_rest = wait_for(_driver_locked(s), timeout=30)
        assert at_rest, drv.log()
        assert at_rest["safety_state"] == "STOP1"
        assert at_rest["session_state"] in ("MONITORING_WAIT", "IDLE")
        assert at_rest["quality"] in ("POOR", "FAIR")
        assert at_rest["controller"] == "GONE"
        # a new controller: the driver acknowledges the finished stop and a new session runs
        start("controller2", ["controller", str(cell)], tmp_path)
        again = wait_for(_driver_commanding(s), timeout=60)
        assert again, drv.log()
        assert again["safety_state"] == "NORMAL" and again["recoveries"] >= 1
        drv.signal(signal.SIGTERM)
        assert drv.wait(timeout=30) == 0, drv.log()
    rec = np.load(record)
    state, safety, wall = rec["session_state"], rec["safety_state"], rec["wall_time"]
    q, dq = rec["truth/q"], rec["truth/dq"]
    k_kill = int(np.searchsorted(wall, t_kill))  # first cycle after the kill
    assert state[k_kill] == ACTIVE, state[k_kill - 5:k_kill + 5]
    end = k_kill + int(np.argmax(state[k_kill:] != ACTIVE))  # first cycle of the ended session
    # 5 missed replies end it (plus the cycle the kill landed in)
    assert end - k_kill <= 6, (k_kill, end, rec["replied"][k_kill - 3:end + 1])
    assert safety[end - 1] == STOP1  # the step that ended the session stopped the robot
    assert np.abs(dq[k_kill]).max() > 0.01  # it was moving when the controller died
    second = end + int(np.argmax(state[end:] == ACTIVE))
    assert second > end
    assert np.abs(dq[end:second][-20:]).max() < 1e-3  # at rest before the new session
    assert np.all(q >= Q_MIN) and np.all(q <= Q_MAX)  # no limit crossed
    new = state[second:] == ACTIVE
    assert np.abs(rec["command/tau"][second:][new]).max() > 0.0  # the new controller commands torques


@pytest.mark.parametrize("mode", MODES)
def test_killed_driver_stops_commanding_and_controller_reconnects(tmp_path, mode):
    cell = _cell(tmp_path, mode)
    eps = endpoints(cell)
    with processes() as start, client(eps["driver"], eps["controller"]) as s:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        assert wait_for(_driver_commanding(s, 100), timeout=60), drv.log() + ctl.log()
        drv.signal(signal.SIGKILL)
        drv.wait(timeout=10)

        def stale():
            st = _status(s, "controller")
            return st if st and st["state"] == "stale" and st["driver"] == "GONE" else None

        st = wait_for(stale, timeout=30)
        assert st, ctl.log()
        assert st["commanding"] is False and st["stale_events"] >= 1
        assert any("state_stale" in e for e in st["events"])
        assert "not commanding" in ctl.log()
        start("driver2", ["driver", str(cell)], tmp_path)
        assert wait_for(_driver_commanding(s, 50), timeout=60), ctl.log()
        st = _status(s, "controller")
        assert st["commanding"] is True and st["state"] == "fresh" and st["reconnects"] == 1
        assert st["driver"] == "ALIVE"
        assert ctl.alive()


def test_sigstopped_controller_is_detected_by_heartbeat(tmp_path):
    cell = write_cell(tmp_path, mode="lockstep")
    eps = endpoints(cell)
    with processes() as start, client(eps["driver"], eps["controller"]) as s:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        assert wait_for(_driver_commanding(s, 100), timeout=60), drv.log() + ctl.log()
        watch = PeerWatch(s, ProcessKeys("cell/iiwa/controller"), timeout=0.25)
        assert wait_for(lambda: watch.update() == PeerState.ALIVE and watch.token, timeout=10)
        ctl.signal(signal.SIGSTOP)
        try:
            stalled = wait_for(lambda: (st := _status(s, "driver")) and st["controller"] == "STALLED" and st,
                               timeout=30)
            assert stalled, drv.log()
            assert stalled["robot_counters"]["missed"] >= 0
            # liveliness alone still reports the stopped controller as present; its heartbeat does not
            assert watch.token and watch.update() == PeerState.STALLED
            # lockstep did not hang on it: the cycles ran on, missed, and the session ended
            ended = wait_for(_driver_locked(s), timeout=30)
            assert ended and ended["safety_state"] == "STOP1", (ended, drv.log())
        finally:
            ctl.signal(signal.SIGCONT)
            watch.close()
        assert wait_for(_driver_commanding(s), timeout=60), drv.log() + ctl.log()
        assert _status(s, "driver")["controller"] == "ALIVE"


@pytest.mark.parametrize("mode", MODES)
def test_malformed_messages_are_rejected_and_counted(tmp_path, mode):
    good = encode_command(CommandMessage(seq=1, joint_position=np.zeros(7), torque=np.zeros(7)), 1)
    nan = bytearray(good)
    nan[-8:] = struct.pack("<d", float("nan"))
    bad = {
        "truncated": good[:20],
        "bad_length": good[:-3],
        "bad_version": good[:4] + struct.pack("<H", 9) + good[6:],
        "non_finite": bytes(nan),
        "bad_robot": good[:8] + struct.pack("<I", 99) + good[12:],
        "bad_magic": b"JUNK" + good[4:],
    }
    # the same payloads on the state topic: a command is not a monitoring message (bad_type)
    as_state = {"truncated": 4, "bad_version": 3, "bad_magic": 3, "bad_type": 9}
    cell = _cell(tmp_path, mode)
    eps = endpoints(cell)
    with processes() as start, client(eps["driver"], eps["controller"]) as s:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        assert wait_for(_driver_commanding(s, 50), timeout=60), drv.log() + ctl.log()
        # the client's own link to the controller is up (peers do not forward): the states reach it
        assert wait_for(lambda: _status(s, "controller"), timeout=30), ctl.log()
        cmd_pub = s.declare_publisher("cell/iiwa/fri/command")
        state_pub = s.declare_publisher("cell/iiwa/fri/state")
        for payload in bad.values():
            for _ in range(3):
                cmd_pub.put(payload)
                state_pub.put(payload)
                time.sleep(0.003)
        state_pub.put(b"")

        def counted(who, expected):
            def pred():
                st = _status(s, who)
                rej = st["decode"]["rejected"] if st else {}
                return st if all(rej.get(r, 0) >= k for r, k in expected.items()) else None
            return pred

        assert wait_for(counted("driver", dict.fromkeys(bad, 3)), timeout=30), drv.log()
        assert wait_for(counted("controller", as_state), timeout=30), (
            f"controller rejected {(_status(s, 'controller') or {}).get('decode')}\n{ctl.log()}")
        assert drv.alive() and ctl.alive()
        # nothing malformed reached the robot, and the session runs on the real commands
        st = wait_for(_driver_commanding(s), timeout=30)
        assert st and st["robot_counters"]["rejected_non_finite"] == 0
        assert st["robot_counters"]["rejected_length"] == 0


class _Sample:
    def __init__(self, data):
        self.payload = type("P", (), {"to_bytes": lambda _s: data})()
        self.attachment = None


def test_realtime_controller_skips_states_queued_past_the_reply_window(tmp_path):
    from drivers.fri.protocol import (
        ClientCommandMode,
        ConnectionQuality,
        ControlMode,
        DriveState,
        MonitoringMessage,
        OperationMode,
        SafetyState,
        SessionState,
    )
    from drivers.fri.wire import encode_monitoring
    from service.config.cell import load_cell, load_robot_setup
    from service.nodes.controller_node import ControllerNode

    cell = load_cell(write_cell(tmp_path, mode="realtime"))
    node = ControllerNode(cell, load_robot_setup(cell, None))
    q = np.zeros(7)

    def state(k):
        t_ns = k * 1_000_000
        msg = MonitoringMessage(
            seq=k, time_sec=t_ns // 10**9, time_nsec=t_ns % 10**9, sample_time=1e-3,
            session_state=SessionState.MONITORING_WAIT, quality=ConnectionQuality.POOR,
            safety_state=SafetyState.NORMAL, drive_state=DriveState.ACTIVE, operation_mode=OperationMode.AUT,
            control_mode=ControlMode.JOINT_IMPEDANCE, command_mode=ClientCommandMode.TORQUE,
            tracking_performance=1.0, measured_position=q, measured_torque=q, commanded_position=q,
            commanded_torque=q, external_torque=q, ipo_position=q)
        return _Sample(encode_monitoring(msg, 1))

    def arrive(k, t, done_before):
        node._done_at = t - done_before
        skip = node._backlogged(state(k), t)
        if not skip:
            node.last_seq = k
        return skip

    t0 = 100.0
    # on time: arrivals 1 ms apart with 0.1 ms transport delay, never queued
    assert not any(arrive(k, t0 + k * 1e-3 + 1e-4, 5e-4) for k in range(50))
    # a slow cycle: the next state waited 0.3 ms behind it (queued, but still answerable)
    assert not arrive(50, t0 + 50e-3 + 4e-4, 1e-6)
    # fallen behind: queued and 1.2 ms past its publication -> skipped, and so is the next queued one
    assert arrive(51, t0 + 51e-3 + 1.3e-3, 1e-6)
    assert arrive(52, t0 + 52e-3 + 1.1e-3, 1e-6)
    # the newest arrives fresh (not queued): answered again
    assert not arrive(53, t0 + 53e-3 + 1e-4, 4e-4)
    # late but not queued (the driver's clock re-synchronised): answered
    assert not arrive(54, t0 + 60e-3 + 1e-4, 5e-4)
    assert node.backlog_skips == 2
    node.mode = "lockstep"
    assert not arrive(55, t0 + 70e-3, 1e-6)  # lockstep answers every state
