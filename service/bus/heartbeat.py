"""Application heartbeat and peer watching.

A liveliness token is kept alive by Zenoh's own (Rust) threads, so a process stalled in Python
(SIGSTOP, a deadlock, an endless computation) still looks alive. Each process therefore also
publishes a heartbeat from its *main loop*; `PeerWatch` combines both: a peer whose token is
present but whose heartbeat is stale is STALLED.

Heartbeat layout (little endian): the common 32-byte header of `drivers.fri.wire` (type
HEARTBEAT, n = 0, sequence = beat counter, stamp = sender's monotonic clock [ns]) then::

    offset size field
    32     4    pid of the sender
    36     4    flags (reserved, 0)
    40     8    heartbeat period [s]
"""

from __future__ import annotations

import os
import struct
import time
from dataclasses import dataclass
from enum import IntEnum

import zenoh

from drivers.fri.wire import HEADER_SIZE, DecodeError, DecodeStats, MessageType, pack_header, read_header
from service.bus.keys import ProcessKeys
from service.bus.session import undeclare

_BODY = struct.Struct("<IId")
HEARTBEAT_SIZE = HEADER_SIZE + _BODY.size


@dataclass(frozen=True, slots=True)
class Beat:
    """One decoded heartbeat."""

    robot_id: int
    counter: int
    stamp_ns: int
    pid: int
    period: float


def encode_heartbeat(robot_id: int, counter: int, period: float, *, pid: int | None = None) -> bytes:
    """Encode one heartbeat."""
    buf = bytearray(HEARTBEAT_SIZE)
    pack_header(buf, MessageType.HEARTBEAT, robot_id, 0, counter, time.monotonic_ns())
    _BODY.pack_into(buf, HEADER_SIZE, os.getpid() if pid is None else pid, 0, period)
    return bytes(buf)


def decode_heartbeat(data: bytes | bytearray | memoryview) -> Beat:
    """Decode and validate a heartbeat.

    Raises:
        DecodeError: As `drivers.fri.wire.read_header`, plus bad_length and bad_value.
    """
    rid, _n, seq, stamp = read_header(data, MessageType.HEARTBEAT, n=0, min_n=0)
    if len(data) != HEARTBEAT_SIZE:
        raise DecodeError("bad_length", f"expected {HEARTBEAT_SIZE} bytes, got {len(data)}")
    pid, _flags, period = _BODY.unpack_from(data, HEADER_SIZE)
    if not 0.0 < period < 3600.0:
        raise DecodeError("bad_value", f"heartbeat period must be in (0, 3600) s, got {period}")
    return Beat(rid, seq, stamp, pid, period)


class Heartbeat:
    """Publishes the process's heartbeat; call `beat` from the main loop as often as you like.

    Args:
        session: The process's session.
        keys: The process's keys.
        robot_id: Robot id in the header (0 for cell-wide processes).
        period: Heartbeat period [s].
    """

    def __init__(self, session: zenoh.Session, keys: ProcessKeys, *, robot_id: int = 0,
                 period: float = 0.02) -> None:
        self.period = period
        self.robot_id = robot_id
        self.counter = 0
        self._pub = session.declare_publisher(keys.heartbeat, express=True)
        self._next = 0.0

    def beat(self, now: float | None = None) -> bool:
        """Publish if a period has passed since the last beat; returns True if it published."""
        now = time.perf_counter() if now is None else now
        if now < self._next:
            return False
        self._next = now + self.period
        self._pub.put(encode_heartbeat(self.robot_id, self.counter, self.period))
        self.counter += 1
        return True

    def close(self) -> None:
        """Undeclare the publisher."""
        undeclare(self._pub)


class PeerState(IntEnum):
    """What a watched peer looks like."""

    UNKNOWN = 0
    """Never seen."""
    ALIVE = 1
    """Heartbeat fresh."""
    STALLED = 2
    """Liveliness token present, heartbeat stale: the process exists but its loop does not run."""
    GONE = 3
    """Token gone and heartbeat stale."""


class PeerWatch:
    """Watches one peer's liveliness token and heartbeat; call `update` from the main loop.

    Args:
        session: The process's session.
        keys: The watched peer's keys.
        timeout: Heartbeat age beyond which the peer is stale [s].
    """

    def __init__(self, session: zenoh.Session, keys: ProcessKeys, *, timeout: float = 0.25) -> None:
        self.keys = keys
        self.timeout = timeout
        self.stats = DecodeStats()
        self._hb = session.declare_subscriber(keys.heartbeat, zenoh.handlers.RingChannel(4))
        self._live = session.liveliness().declare_subscriber(
            keys.alive, zenoh.handlers.FifoChannel(64), history=True
        )
        self.token = False
        self.last_beat: Beat | None = None
        self.last_beat_at = -float("inf")
        self._token_at = -float("inf")
        self._token_lost_at = -float("inf")
        self.state = PeerState.UNKNOWN
        self.restarts = 0

    def update(self, now: float | None = None) -> PeerState:
        """Drain the received beats and token changes; returns the (possibly new) state.

        A dropped token (the peer's session closed or its link died) makes the peer GONE at
        once; a fresh heartbeat after that (a restarted peer) makes it ALIVE again.
        """
        now = time.perf_counter() if now is None else now
        while (s := self._live.try_recv()) is not None:
            present = s.kind == zenoh.SampleKind.PUT
            if present and not self.token:
                self._token_at = now
            if not present and self.token:
                self._token_lost_at = now
            self.token = present
        while (s := self._hb.try_recv()) is not None:
            try:
                beat = decode_heartbeat(s.payload.to_bytes())
            except DecodeError as err:
                self.stats.reject(err)
                continue
            self.stats.accepted += 1
            if self.last_beat is not None and beat.pid != self.last_beat.pid:
                self.restarts += 1
            self.last_beat = beat
            self.last_beat_at = now
        fresh = now - self.last_beat_at <= self.timeout
        if not self.token and self._token_lost_at >= self.last_beat_at:
            self.state = PeerState.GONE
        elif fresh:
            self.state = PeerState.ALIVE
        elif self.token:
            # a token without beats yet: give a starting process one timeout to beat
            self.state = PeerState.ALIVE if now - self._token_at <= self.timeout else PeerState.STALLED
        elif self.last_beat is not None or self.state != PeerState.UNKNOWN:
            self.state = PeerState.GONE
        return self.state

    @property
    def beat_age(self) -> float:
        """Seconds since the last heartbeat (inf if none)."""
        return time.perf_counter() - self.last_beat_at

    def close(self) -> None:
        """Undeclare the subscribers."""
        undeclare(self._hb, self._live)
