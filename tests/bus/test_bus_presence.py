import os
import signal
import struct

import pytest
from bus_helpers import HERE, child, endpoint, session, wait_for

from drivers.fri.wire import HEADER_SIZE, DecodeError
from service.bus.heartbeat import HEARTBEAT_SIZE, PeerState, PeerWatch, decode_heartbeat, encode_heartbeat
from service.bus.keys import ProcessKeys
from service.bus.presence import query_alive, query_status

CHILD = str(HERE / "presence_child.py")


def test_heartbeat_round_trip():
    beat = decode_heartbeat(encode_heartbeat(3, 41, 0.02, pid=1234))
    assert (beat.robot_id, beat.counter, beat.pid, beat.period) == (3, 41, 1234, 0.02)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda b: b[:20], "truncated"),
        (lambda b: b[:-1], "bad_length"),
        (lambda b: b[:4] + struct.pack("<H", 99) + b[6:], "bad_version"),
        (lambda b: b[:6] + struct.pack("<H", 1) + b[8:], "bad_type"),
        (lambda b: b"XXXX" + b[4:], "bad_magic"),
        (lambda b: b[:HEADER_SIZE + 8] + struct.pack("<d", float("nan")), "bad_value"),
    ],
)
def test_heartbeat_rejects_malformed(mutate, reason):
    data = encode_heartbeat(1, 1, 0.02)
    assert len(data) == HEARTBEAT_SIZE
    with pytest.raises(DecodeError) as exc:
        decode_heartbeat(mutate(data))
    assert exc.value.reason == reason


def test_watch_sees_alive_stalled_by_sigstop_and_gone():
    ep = endpoint()
    keys = ProcessKeys("cell/r1/child")
    with child(CHILD, ep, keys.scope) as p, session(connect=[ep]) as s:
        watch = PeerWatch(s, keys, timeout=0.15)
        try:
            assert wait_for(lambda: watch.update() == PeerState.ALIVE and watch.last_beat is not None)
            assert watch.last_beat is not None and watch.last_beat.pid == p.pid
            assert watch.last_beat.robot_id == 7
            status = query_status(s, "cell/**/status", timeout=2.0)
            assert status["cell/r1/child/status"]["role"] == "child"
            assert status["cell/r1/child/status"]["nan"] is None
            assert query_alive(s, "cell/**/alive") == ["cell/r1/child/alive"]

            os.kill(p.pid, signal.SIGSTOP)
            # the token is kept by zenoh's threads, which are stopped too, but the link stays
            # open: liveliness alone still says "alive"; the heartbeat says stalled
            assert wait_for(lambda: watch.update() == PeerState.STALLED, timeout=5)
            assert watch.token
            os.kill(p.pid, signal.SIGCONT)
            assert wait_for(lambda: watch.update() == PeerState.ALIVE, timeout=5)

            os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=5)
            assert wait_for(lambda: watch.update() == PeerState.GONE, timeout=10)
            assert not watch.token
        finally:
            watch.close()


def test_child_stops_cleanly_on_sigterm():
    ep = endpoint()
    with child(CHILD, ep, "cell/r1/child") as p:
        assert p.stdout is not None
        assert p.stdout.readline().strip() == b"ready"
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=5) == 0
        assert b"stopped by SIGTERM" in p.stdout.read()
