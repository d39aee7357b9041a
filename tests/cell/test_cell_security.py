"""Bus security across real processes: authentication, access control, FRI client binding.

- A process without valid credentials cannot open a session with a secure cell's driver.
- A process with valid but non-controller credentials that answers every state with a well-formed
  command (1,000 of them) gets 0 applied: the driver's access control drops them on arrival.
  The same rogue against an insecure driver does command the robot (the test can fail).
- A second client with the controller's own credentials: the driver's FRI session stays bound
  to the controller that opened it; the 1,000 foreign commands are counted and never applied.
"""

import os
import stat
import subprocess
import sys
import time

import numpy as np
import zenoh
from cell_helpers import endpoints, processes, wait_for, write_cell

from drivers.fri.protocol import CommandMessage
from drivers.fri.wire import decode_monitoring, encode_command
from service.bus.presence import query_status
from service.bus.security import read_credentials, write_credentials
from service.bus.session import BusConfig, close_session, open_session
from service.config.cell import load_cell

N_ROGUE = 1000


def _secure_cell(tmp_path, mode="realtime", secure=True):
    cell = write_cell(tmp_path, mode=mode, extra={"security": {"mode": "on" if secure else "off"}})
    if secure:
        c = load_cell(cell)
        assert write_credentials(c.security.credentials, c.identities())
    return cell


def _session(cell, identity=None, *, eps=None):
    c = load_cell(cell)
    bus = BusConfig(connect=eps or [endpoints(cell)["driver"]], connect_timeout_ms=500)
    return open_session(c.secure_bus(bus, identity) if identity else bus)


def _driver_status(s):
    return query_status(s, "cell/iiwa/driver/status", timeout=0.5).get("cell/iiwa/driver/status")


def _rogue_commands(s, count, *, attachment=None, timeout=60.0):
    """Answer the newest state with a valid hold command until ``count`` were sent."""
    sub = s.declare_subscriber("cell/iiwa/fri/state", zenoh.handlers.RingChannel(1))
    pub = s.declare_publisher("cell/iiwa/fri/command", express=True)
    sent, end, last = 0, time.monotonic() + timeout, -1
    try:
        while sent < count and time.monotonic() < end:
            sample = sub.try_recv()
            if sample is None:
                time.sleep(0.0002)
                continue
            msg = decode_monitoring(sample.payload.to_bytes(), n=7, robot_id=1)
            if msg.seq == last:
                continue
            last = msg.seq
            cmd = CommandMessage(seq=msg.seq, joint_position=msg.measured_position, torque=np.zeros(7))
            pub.put(encode_command(cmd, 1), attachment=attachment)
            sent += 1
    finally:
        sub.undeclare()
        pub.undeclare()
    return sent


def test_credentials_file_and_secure_bus(tmp_path):
    cell = write_cell(tmp_path, extra={"security": {"mode": "on"}})
    c = load_cell(cell)
    path = c.security.credentials
    assert path == tmp_path / "runs" / "credentials"
    assert not c.secure or not path.exists()
    p = subprocess.run([sys.executable, "-m", "service.cli", "credentials", str(cell)], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    creds = read_credentials(path)
    assert sorted(creds) == sorted(c.identities())
    assert len(set(creds.values())) == len(creds)  # one random password each
    assert not write_credentials(path, ["x"])  # never overwritten without force
    bus = c.driver_bus(c.robots[0])
    assert bus.auth is not None and bus.auth.user == "iiwa.driver"
    assert bus.auth.password == creds["iiwa.driver"] and creds["iiwa.driver"] not in repr(bus)
    cmd_rule = next(r for r in bus.acl if "cell/iiwa/fri/command" in r.key_exprs)
    assert cmd_rule.owners == ["iiwa.controller"]
    insecure = c.with_security("off")
    assert insecure.driver_bus(insecure.robots[0]).auth is None
    # phri up on a secure cell with --insecure warns
    args = ["up", str(cell), "--insecure", "--duration", "0.05", "--no-monitor", "--mode", "lockstep"]
    p = subprocess.run([sys.executable, "-m", "service.cli", *args], capture_output=True, text=True,
                       timeout=120)
    assert "INSECURE" in p.stderr and p.returncode == 0, p.stderr[-2000:]


def test_rogue_without_credentials_cannot_connect_and_non_controller_applies_0_of_1000(tmp_path):
    cell = _secure_cell(tmp_path)
    with processes() as start:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        status = _session(cell, "status")
        try:
            assert wait_for(lambda: _driver_status(status), timeout=60), drv.log()
            # no credentials, wrong password, unknown user: no session with the driver
            for kind in ("none", "wrong", "unknown"):
                c = load_cell(cell)
                bus = BusConfig(connect=[endpoints(cell)["driver"]], connect_timeout_ms=500)
                if kind != "none":
                    auth = c.secure_bus(bus, "tools").auth
                    assert auth is not None
                    bad = {"password": "x" * 12} if kind == "wrong" else {"user": "eve"}
                    auth = auth.model_copy(update=bad)
                    bus = bus.model_copy(update={"auth": auth})
                s = open_session(bus)
                try:
                    time.sleep(0.5)
                    assert list(s.info.peers_zid()) == [], kind
                    assert query_status(s, "cell/**/status", timeout=0.3) == {}
                finally:
                    close_session(s)
            # valid credentials of a non-controller identity: a perfect rogue controller
            rogue = _session(cell, "tools")
            try:
                assert wait_for(lambda: list(rogue.info.peers_zid()), timeout=10)
                sent = _rogue_commands(rogue, N_ROGUE)
            finally:
                close_session(rogue)
            assert sent == N_ROGUE
            time.sleep(0.2)
            st = _driver_status(status)
        finally:
            close_session(status)
    print(f"\nrogue with non-controller credentials: sent {sent}, driver decoded {st['decode']['accepted']}, "
          f"applied {st['replies']}, commanding cycles {st['session_cycles']['COMMANDING_ACTIVE']}")
    assert st["decode"]["accepted"] == 0 and sum(st["decode"]["rejected"].values()) == 0
    assert st["replies"] == 0 and st["foreign_commands"] == 0
    assert st["session_cycles"]["COMMANDING_ACTIVE"] == 0 and st["session_cycles"]["MONITORING_READY"] == 0


def test_the_same_rogue_commands_an_insecure_driver(tmp_path):
    cell = _secure_cell(tmp_path, secure=False)
    with processes() as start:
        drv = start("driver", ["driver", str(cell), "--insecure"], tmp_path)
        s = _session(cell)
        try:
            assert wait_for(lambda: _driver_status(s), timeout=60), drv.log()
            sent = _rogue_commands(s, 300)
            st = _driver_status(s)
        finally:
            close_session(s)
    assert sent == 300
    assert st["decode"]["accepted"] >= 250, st["decode"]  # nothing stops it
    assert st["bindings"] >= 1 and st["foreign_commands"] == 0


def test_driver_ignores_a_second_client_with_controller_credentials(tmp_path):
    cell = _secure_cell(tmp_path, mode="lockstep")
    with processes() as start:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        status = _session(cell, "status")
        try:
            def commanding():
                st = _driver_status(status)
                return st if st and st["session_state"] == "COMMANDING_ACTIVE" else None

            assert wait_for(commanding, timeout=90), drv.log() + ctl.log()
            before = _driver_status(status)
            twin = _session(cell, "iiwa.controller")
            twin_id = str(twin.info.zid())
            try:
                sent = _rogue_commands(twin, N_ROGUE, attachment=twin_id.encode())
            finally:
                close_session(twin)
            time.sleep(0.3)
            after = _driver_status(status)
        finally:
            close_session(status)
    foreign = after["foreign_commands"] - before["foreign_commands"]
    print(f"\nsecond client with controller credentials: sent {sent}, ignored {foreign}, "
          f"controller replies {after['replies'] - before['replies']}, bindings {after['bindings']}")
    assert sent == N_ROGUE
    assert foreign == N_ROGUE  # every one arrived (the identity may put) and none was applied
    assert after["bindings"] == 1 and after["session_state"] == "COMMANDING_ACTIVE"
    assert after["replies"] > before["replies"]
    assert after["client"] == before["client"] != twin_id
