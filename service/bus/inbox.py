"""Receive the samples of one key on the calling thread, with a deadline.

A blocking ``recv`` on a Zenoh channel is the fastest way to wait for a message from Python (the
GIL is released, the wake-up comes straight from Zenoh's thread), but it has no timeout. `Inbox`
adds one: a small waker thread publishes a session-local, marked, empty sample on the same key
when an armed deadline passes, which ends the wait. The waker only runs while a wait is armed;
it never touches the received data.

Telling the waker about a new deadline wakes it (a thread switch). A periodic caller that knows
its next deadline ahead (the driver: the next cycle's reply deadline) calls `arm` while it is
idle, so that the wait itself starts without waking anyone: the one wake-up on the latency path
is then the sample's. (A subscriber callback feeding a queue with a timed get was measured
slower: ~45 µs more per round trip, the GIL hand-off on Zenoh's thread.)
"""

from __future__ import annotations

import math
import os
import threading
import time

import zenoh

from service.bus.session import undeclare


class Inbox:
    """A subscriber read by the calling thread, with `recv` deadlines.

    Args:
        session: The process's session.
        key: Key expression to subscribe to.
        capacity: Channel capacity [samples].
        keep_newest: True: a ring channel that drops the oldest samples when full (state
            streams); False: a FIFO channel (nothing is dropped unless Zenoh drops it).
    """

    def __init__(self, session: zenoh.Session, key: str, *, capacity: int = 16,
                 keep_newest: bool = True) -> None:
        self.key = key
        handler: zenoh.handlers.RingChannel[zenoh.Sample] | zenoh.handlers.FifoChannel[zenoh.Sample]
        if keep_newest:
            handler = zenoh.handlers.RingChannel(max(capacity, 4))
        else:
            handler = zenoh.handlers.FifoChannel(max(capacity, 4))
        self._sub = session.declare_subscriber(key, handler)
        self._wake = session.declare_publisher(key, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        self._token = os.urandom(16)
        self._cv = threading.Condition(threading.Lock())
        self._deadline = math.inf  # of the wait in progress
        self._armed = math.inf  # of a wait announced ahead (`arm`)
        self._target = math.inf  # what the waker sleeps towards
        self._closed = False
        self.wakes = 0
        self._thread = threading.Thread(target=self._run, name=f"inbox:{key}", daemon=True)
        self._thread.start()

    def _is_wake(self, sample: zenoh.Sample) -> bool:
        att = sample.attachment
        return att is not None and att.to_bytes() == self._token

    def poll(self) -> zenoh.Sample | None:
        """The next received sample, or None at once if there is none."""
        while True:
            s = self._sub.try_recv()
            if s is None or not self._is_wake(s):
                return s

    def arm(self, deadline: float) -> None:
        """Announce the deadline of a coming `recv`, so that `recv` need not wake the waker.

        Call it while idle (e.g. before sleeping until the next cycle); a `recv` whose deadline
        is not earlier than the armed one then starts without a thread switch. An armed deadline
        that passes without a wait is dropped.
        """
        with self._cv:
            self._armed = deadline
            if deadline < self._target:
                self._cv.notify()

    def recv(self, deadline: float, *, spin: float = 0.0) -> zenoh.Sample | None:
        """Wait for the next sample until ``deadline`` (``time.perf_counter()`` [s]).

        Args:
            deadline: When to give up.
            spin: Poll (yielding the CPU between polls) for up to this long [s] before blocking.
                Spinning avoids the wake-up latency of a sleeping thread, at the price of a busy
                CPU; use it only with a CPU per process.

        Returns:
            The sample, or None if the deadline passed first. A signal handler runs within
            about 0.1 s even while waiting.
        """
        s = self.poll()
        if s is not None or time.perf_counter() >= deadline:
            return s
        if spin > 0.0:
            end = min(deadline, time.perf_counter() + spin)
            while time.perf_counter() < end:
                s = self.poll()
                if s is not None:
                    return s
                os.sched_yield()
            if time.perf_counter() >= deadline:
                return None
        with self._cv:
            self._deadline = deadline
            if deadline < self._target:
                self._cv.notify()  # else the waker wakes earlier anyway and re-reads it
        try:
            while True:
                s = self._sub.recv()
                if not self._is_wake(s):
                    return s
                if time.perf_counter() >= deadline:
                    return None
        finally:
            with self._cv:
                self._deadline = math.inf

    def recv_batch(self, deadline: float, *, spin: float = 0.0) -> list[zenoh.Sample]:
        """Like `recv`, then drain what else is queued.

        Returns:
            Every received sample, oldest first; empty if the deadline passed.
        """
        s = self.recv(deadline, spin=spin)
        if s is None:
            return []
        out = [s]
        while (nxt := self.poll()) is not None:
            out.append(nxt)
        return out

    def _run(self) -> None:
        with self._cv:
            while not self._closed:
                t = min(self._deadline, self._armed)
                if math.isinf(t):
                    self._target = math.inf
                    self._cv.wait()
                    continue
                now = time.perf_counter()
                if t > now:
                    self._target = t
                    self._cv.wait(t - now)
                    continue
                if self._armed <= now:
                    self._armed = math.inf
                if self._deadline > now:
                    continue
                self._deadline = math.inf
                self.wakes += 1
                self._cv.release()
                try:
                    self._wake.put(b"", attachment=self._token)
                except zenoh.ZError:
                    return
                finally:
                    self._cv.acquire()

    def close(self) -> None:
        """Stop the waker and undeclare the subscriber (idempotent)."""
        with self._cv:
            if self._closed:
                return
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout=1.0)
        undeclare(self._wake, self._sub)
