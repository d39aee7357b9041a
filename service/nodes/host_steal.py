"""Steal time: how long the hypervisor ran something else while a vCPU of this guest wanted to run.

A guest on shared host cores loses its vCPUs now and then; the kernel counts that time per CPU
(``steal``, the eighth value of each ``cpuN`` line of ``/proc/stat``, in clock ticks of
``1 / SC_CLK_TCK`` s, 10 ms on Linux). A 1 kHz cell cannot ride through a stolen vCPU: a few
milliseconds of steal on the controller's CPU are a few missed replies. `read_steal` gives the
counters, `StealSampler` records them over a run so that bad cycles can be laid beside them
(`service.nodes.cycle_report`). The counters only move in whole ticks: a single 5 ms theft shows
up in about half of the cases, so a sampled steal trace is a lower bound of the stolen time.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path

import numpy as np

from service.errors import PhriError

log = logging.getLogger(__name__)

PROC_STAT = Path("/proc/stat")
TICK = 1.0 / os.sysconf("SC_CLK_TCK")
"""Length of one ``/proc/stat`` clock tick [s]."""


def read_steal(path: Path = PROC_STAT) -> dict[int, float]:
    """Steal time of every CPU since boot [s] (empty where the kernel reports none).

    Raises:
        PhriError: ``path`` cannot be read or a ``cpuN`` line is malformed.
    """
    try:
        text = path.read_text(encoding="ascii")
    except OSError as exc:
        raise PhriError(f"steal time: cannot read {path}: {exc}") from exc
    out: dict[int, float] = {}
    for line in text.splitlines():
        if not line.startswith("cpu") or line.startswith("cpu "):
            continue
        f = line.split()
        try:
            if len(f) < 9:
                raise ValueError("fewer than 8 counters")
            out[int(f[0][3:])] = int(f[8]) * TICK
        except ValueError as exc:
            raise PhriError(f"steal time: malformed line in {path}: {line!r}") from exc
    return out


class StealSampler:
    """Samples the steal counters of some CPUs on a thread of its own.

    Each sample is a row ``(time.perf_counter() [s], steal of cpus[0] [s], steal of cpus[1], ...)``
    in a preallocated table; when it is full, sampling stops (counted in ``dropped``). A failed
    read ends the sampling; `stop` raises it.

    Args:
        cpus: CPUs to sample.
        period: Sampling period [s].
        capacity: Rows kept.
        path: The ``/proc/stat`` to read (tests point it elsewhere).

    Raises:
        PhriError: No CPUs, a CPU the kernel does not report, or a period not above 0.
    """

    def __init__(self, cpus: list[int], *, period: float = 0.01, capacity: int = 200_000,
                 path: Path = PROC_STAT) -> None:
        if not cpus or not period > 0.0:
            raise PhriError(f"steal sampler: cpus {cpus} and period {period}: "
                            "need at least one CPU and a period > 0")
        known = read_steal(path)
        missing = [c for c in cpus if c not in known]
        if missing:
            raise PhriError(f"steal sampler: CPUs {missing} not in {path} (it lists {sorted(known)})")
        self.cpus = list(cpus)
        self.period = period
        self._path = path
        self._rows = np.zeros((capacity, 1 + len(cpus)))
        self.rows = 0
        self.dropped = 0
        self._stop = threading.Event()
        self._error: PhriError | None = None
        self._thread = threading.Thread(target=self._run, name="steal-sampler", daemon=True)

    def start(self) -> StealSampler:
        """Start sampling (returns self)."""
        self._sample()
        self._thread.start()
        return self

    def stop(self) -> np.ndarray:
        """Stop sampling; returns the rows taken (a copy, shape (samples, 1 + len(cpus))).

        Raises:
            PhriError: A read failed while sampling.
        """
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self._error is not None:
            raise self._error
        self._sample()
        return self._rows[: self.rows].copy()

    def _sample(self) -> None:
        if self.rows >= self._rows.shape[0]:
            self.dropped += 1
            return
        steal = read_steal(self._path)
        row = self._rows[self.rows]
        row[0] = time.perf_counter()
        for i, c in enumerate(self.cpus):
            row[1 + i] = steal[c]
        self.rows += 1

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self._sample()
            except PhriError as exc:
                self._error = exc
                return


class StealWatch:
    """A process's view of the steal on its CPUs: totals for its status, a warning when it grows.

    `update` reads ``/proc/stat`` at most every ``every`` seconds (a read: p50 19 / p99 30 µs on the
    2-vCPU VM), so it can sit in a loop's housekeeping. It warns (rate-limited to one line per
    ``warn_every``) when an interval saw steal: on shared host cores a few milliseconds of it end an
    FRI session.

    Args:
        cpus: The process's CPUs (None or empty: every CPU).
        every: Seconds between reads.
        warn_every: Seconds between warnings.
        path: The ``/proc/stat`` to read.
    """

    def __init__(self, cpus: list[int] | None = None, *, every: float = 1.0, warn_every: float = 60.0,
                 path: Path = PROC_STAT) -> None:
        self._path = path
        self.every = every
        self.warn_every = warn_every
        try:
            start = read_steal(path)
        except PhriError as exc:
            log.info("steal time not available: %s", exc)
            start = {}
        self.cpus = sorted(start) if not cpus else [c for c in cpus if c in start]
        self._start = sum(start.get(c, 0.0) for c in self.cpus)
        self._last = self._start
        self.total = 0.0
        """Steal on the CPUs since the start [s]."""
        self.worst = 0.0
        """Most steal in one interval [s]."""
        self._next = 0.0
        self._next_warn = 0.0
        self.warnings = 0

    def update(self, now: float) -> None:
        """Read the counters if ``every`` has passed since the last read (``now``: perf_counter [s])."""
        if now < self._next or not self.cpus:
            return
        self._next = now + self.every
        try:
            steal = read_steal(self._path)
        except PhriError:
            return
        cur = sum(steal.get(c, 0.0) for c in self.cpus)
        step = cur - self._last
        self._last = cur
        self.total = cur - self._start
        self.worst = max(self.worst, step)
        if step > 0.0 and now >= self._next_warn:
            self._next_warn = now + self.warn_every
            self.warnings += 1
            log.warning("the host took %.0f ms from CPUs %s in the last %.0f s (steal time; %.0f ms since "
                        "start): a vCPU on shared host cores, each theft of a few ms costs FRI cycles "
                        "(docs/host.md)", step * 1e3, self.cpus, self.every, self.total * 1e3)

    def summary(self) -> dict[str, object]:
        """``cpus``, ``total_ms``, ``worst_interval_ms`` for a status."""
        return {"cpus": self.cpus, "total_ms": self.total * 1e3, "worst_interval_ms": self.worst * 1e3}
