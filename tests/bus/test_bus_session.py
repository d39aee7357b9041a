import json
import time

import pytest
import zenoh
from bus_helpers import endpoint, session, wait_for

from service.bus.inbox import Inbox
from service.bus.keys import RobotKeys, all_of, all_status, cell_process
from service.bus.session import BusConfig, zenoh_config
from service.errors import ConfigError


def test_config_is_peer_without_scouting_and_with_explicit_endpoints():
    cfg = BusConfig(listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"], connect_timeout_ms=750)
    c = zenoh_config(cfg)
    assert json.loads(c.get_json("mode")) == "peer"
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("scouting/gossip/enabled")) is False
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7448"]
    assert json.loads(c.get_json("connect/timeout_ms")) == 750


def test_no_endpoints_means_no_listening():
    # zenoh's peer default would listen on every interface; ours listens on nothing
    c = zenoh_config(BusConfig())
    assert json.loads(c.get_json("listen/endpoints")) == []


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "tcp:127.0.0.1", "", "foo/bar baz"])
def test_bad_endpoint_rejected(bad):
    with pytest.raises(ValueError, match="endpoint"):
        BusConfig(listen=[bad])


def test_keys_are_namespaced_and_validated():
    k = RobotKeys("cell", "iiwa")
    assert k.state == "cell/iiwa/fri/state"
    assert k.command == "cell/iiwa/fri/command"
    assert k.truth == "cell/iiwa/sim/truth"
    assert k.diag == "cell/iiwa/control/diag"
    assert k.process("driver").status == "cell/iiwa/driver/status"
    assert cell_process("cell", "monitor").alive == "cell/monitor/alive"
    assert zenoh.KeyExpr(all_status("cell")).intersects(k.process("controller").status)
    assert zenoh.KeyExpr(all_status("cell")).intersects(cell_process("cell", "monitor").status)
    assert zenoh.KeyExpr(all_of("cell", "fri/state")).intersects(k.state)
    assert not zenoh.KeyExpr(all_of("other", "fri/state")).intersects(k.state)
    with pytest.raises(ConfigError, match="robot name"):
        RobotKeys("cell", "a/b")
    with pytest.raises(ConfigError, match="cell name"):
        RobotKeys("c*", "a")


def test_pub_sub_between_two_sessions_on_loopback():
    ep = endpoint()
    with session(listen=[ep]) as a, session(connect=[ep]) as b:
        inbox = Inbox(b, "t/x")
        pub = a.declare_publisher("t/x")
        try:
            def got():
                pub.put(b"hello")
                return inbox.recv(time.perf_counter() + 0.05) is not None
            assert wait_for(got, timeout=5.0)
        finally:
            inbox.close()


def test_inbox_deadline_returns_none_and_never_early():
    with session() as s:
        inbox = Inbox(s, "t/none")
        try:
            for wait in (0.0, 0.003, 0.02):
                t0 = time.perf_counter()
                assert inbox.recv(t0 + wait) is None
                assert time.perf_counter() - t0 >= wait
            assert inbox.wakes >= 2
        finally:
            inbox.close()


def test_inbox_keeps_real_samples_and_skips_its_wakes():
    ep = endpoint()
    with session(listen=[ep]) as a, session(connect=[ep]) as b:
        inbox = Inbox(b, "t/y", keep_newest=False)
        pub = a.declare_publisher("t/y")
        try:
            def probe():
                pub.put(b"probe")
                return inbox.recv(time.perf_counter() + 0.02) is not None
            assert wait_for(probe)
            while inbox.poll() is not None:
                pass
            assert inbox.recv(time.perf_counter() + 0.01) is None  # leaves a wake behind at most once
            for i in range(5):
                pub.put(bytes([i]))
            pub.put(b"")  # a remote empty message is data (to be rejected by the decoder), not a wake
            got = []
            while (smp := inbox.recv(time.perf_counter() + 0.5)) is not None and len(got) < 6:
                got.append(smp.payload.to_bytes())
            assert got == [bytes([i]) for i in range(5)] + [b""]
        finally:
            inbox.close()


def test_inbox_recv_batch_returns_everything_queued_in_order():
    with session() as s:
        inbox = Inbox(s, "t/z", capacity=8)
        pub = s.declare_publisher("t/z")
        try:
            for i in range(3):
                pub.put(bytes([i]))
            batch = inbox.recv_batch(time.perf_counter() + 0.5)
            assert [b.payload.to_bytes() for b in batch] == [bytes([i]) for i in range(3)]
            assert inbox.recv_batch(time.perf_counter() + 0.01) == []
        finally:
            inbox.close()


def test_inbox_spin_receives_and_times_out():
    with session() as s:
        inbox = Inbox(s, "t/spin")
        pub = s.declare_publisher("t/spin")
        try:
            t0 = time.perf_counter()
            assert inbox.recv(t0 + 0.005, spin=0.002) is None
            assert time.perf_counter() - t0 >= 0.005
            pub.put(b"x")
            smp = inbox.recv(time.perf_counter() + 1.0, spin=0.5)
            assert smp is not None and smp.payload.to_bytes() == b"x"
        finally:
            inbox.close()


def test_inbox_arm_announces_a_deadline_and_recv_still_never_returns_early():
    with session() as s:
        inbox = Inbox(s, "t/arm")
        pub = s.declare_publisher("t/arm")
        try:
            for wait in (0.002, 0.01):
                t0 = time.perf_counter()
                inbox.arm(t0 + wait)
                assert inbox.recv(t0 + wait) is None
                assert time.perf_counter() - t0 >= wait
            wakes = inbox.wakes
            inbox.arm(time.perf_counter() + 0.002)  # passes without a wait: dropped, no wake sample
            time.sleep(0.01)
            assert inbox.wakes == wakes and inbox.poll() is None
            t0 = time.perf_counter()
            inbox.arm(t0 + 0.5)
            pub.put(b"x")
            smp = inbox.recv(t0 + 0.5)
            assert smp is not None and smp.payload.to_bytes() == b"x"
            assert time.perf_counter() - t0 < 0.4
        finally:
            inbox.close()
