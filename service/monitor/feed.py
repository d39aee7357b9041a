"""A synthetic feed for the monitor: a cell's states and diagnostics without the bus, and its RSS.

    .venv/bin/python -m service.monitor.feed --seconds 600                # the default cell, 10 min
    .venv/bin/python -m service.monitor.feed configs/cells/two_iiwa.yaml --seconds 120 --json

Every robot of the cell publishes a monitoring message each control period (1 kHz for the LBR)
and the controller's diagnostics every ``diag_every`` cycles (100 Hz by default), commanding,
with the joints swinging inside their limits and each Cartesian position task's target moving
on a circle. The messages go straight into `MonitorNode.handle` as fast as it takes them, in
robot-time order; the monitor writes its ``.rrd`` (into a temporary folder unless given) and
batches and flushes by robot time exactly as in a cell. The process's resident set
(``VmRSS`` of ``/proc/self/status``) is sampled every ``sample_s`` of robot time. Critical
points are not fed (the default cell has no geometry process).

Used by ``tests/cell/test_monitor_memory.py`` (in a fresh interpreter, so that the RSS is the
monitor's alone) and as the benchmark behind issue 8's soak finding for the monitor.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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
from drivers.fri.wire import MonitoringEncoder
from service.config.cell import CellConfig, load_cell
from service.errors import PhriError
from service.monitor.monitor import MonitorNode, RobotStreams
from service.nodes.diag import COUNTERS, DiagEncoder, DiagFlags

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CELL = ROOT / "configs" / "cells" / "default.yaml"
SWING = 0.2
"""Amplitude of the joints' swing [rad] (clipped into the limits)."""
SWING_PERIOD = 6.0
"""Period of the joints' swing [s]."""


def rss_kib() -> int:
    """Resident set size of this process [KiB] (``VmRSS`` of ``/proc/self/status``).

    Raises:
        PhriError: No ``/proc/self/status`` with a ``VmRSS`` line (not Linux).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError as err:
        raise PhriError(f"feed: cannot read /proc/self/status: {err}") from err
    raise PhriError("feed: no VmRSS line in /proc/self/status")


@dataclass
class FeedResult:
    """What a feed measured.

    Attributes:
        samples: ``(robot time [s], RSS [KiB])``, the first at robot time 0 (before any message).
        seconds: Robot time fed [s].
        messages: Messages handed to the monitor.
        wall_s: Wall time of the feed [s].
        rrd_bytes: Size of the recording after the final flush [B] (0: no file output).
        flushes: Flushes of the recording.
    """

    samples: list[tuple[float, int]] = field(default_factory=list)
    seconds: float = 0.0
    messages: int = 0
    wall_s: float = 0.0
    rrd_bytes: int = 0
    flushes: int = 0

    def growth_pct(self, t_from: float, t_to: float | None = None) -> float:
        """RSS growth [%] between two robot times.

        From the first sample at or after ``t_from`` [s] to the last sample at or before
        ``t_to`` [s] (None: the last sample).

        Raises:
            PhriError: No sample in ``[t_from, t_to]``.
        """
        sel = [r for t, r in self.samples if t >= t_from and (t_to is None or t <= t_to)]
        if not sel:
            raise PhriError(f"feed: no RSS sample between {t_from} s and {t_to} s of robot time")
        return 100.0 * (sel[-1] - sel[0]) / sel[0]

    def slope_mib_per_min(self, t_from: float) -> float:
        """Least-squares slope of the RSS [MiB per minute of robot time].

        Over the samples from robot time ``t_from`` [s] on.

        Raises:
            PhriError: Fewer than 3 samples from ``t_from`` on.
        """
        sel = np.array([(t, r) for t, r in self.samples if t >= t_from], dtype=float)
        if len(sel) < 3:
            raise PhriError(f"feed: {len(sel)} RSS samples from {t_from} s of robot time, need 3")
        t, r = sel[:, 0] / 60.0, sel[:, 1] / 1024.0
        return float(np.polyfit(t, r, 1)[0])

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"seconds": self.seconds, "messages": self.messages, "wall_s": self.wall_s,
                "rrd_bytes": self.rrd_bytes, "flushes": self.flushes,
                "samples": [[t, r] for t, r in self.samples]}


class _RobotFeed:
    """The messages of one robot: its states every cycle and its diagnostics every ``diag_every``."""

    def __init__(self, rs: RobotStreams) -> None:
        self.rs = rs
        self.key_state = f"{rs.setup.keys.prefix}/fri/state"
        self.key_diag = f"{rs.setup.keys.prefix}/control/diag"
        self.diag_every = rs.setup.entry.diag_every
        n = rs.model.nv
        q0 = np.asarray(rs.setup.scenario.initial.q, dtype=float)
        lo, hi = rs.q_min + SWING, rs.q_max - SWING
        self.q0 = np.clip(q0, np.minimum(lo, hi), np.maximum(lo, hi))
        self.phase = np.linspace(0.0, math.pi, n)
        self.n_rows = sum(rows for _name, _first, rows in rs.constraint_rows)
        self.n_tasks = len(rs.task_names)
        self.state = MonitoringEncoder(n, rs.setup.id)
        self.diag = DiagEncoder(rs.setup.id, n, self.n_tasks, self.n_rows)
        self.zeros = np.zeros(n)
        self.q = np.zeros(n)
        self.dq = np.zeros(n)

    def messages(self, seq: int) -> list[tuple[str, str, bytes]]:
        """The ``(topic, key, payload)`` of cycle ``seq``."""
        t = seq * self.rs.dt
        w = 2.0 * math.pi / SWING_PERIOD
        np.sin(w * t + self.phase, out=self.q)
        self.q *= SWING
        self.q += self.q0
        np.cos(w * t + self.phase, out=self.dq)
        self.dq *= SWING * w
        out = [("state", self.key_state, bytes(self.state.encode(MonitoringMessage(
            seq=seq, time_sec=int(t), time_nsec=round((t % 1.0) * 1e9) % 1_000_000_000,
            sample_time=self.rs.dt, session_state=SessionState.COMMANDING_ACTIVE,
            quality=ConnectionQuality.EXCELLENT, safety_state=SafetyState.NORMAL,
            drive_state=DriveState.ACTIVE,
            operation_mode=OperationMode.AUT, control_mode=ControlMode.JOINT_IMPEDANCE,
            command_mode=ClientCommandMode.TORQUE, tracking_performance=1.0, measured_position=self.q,
            measured_torque=self.zeros, commanded_position=self.q, commanded_torque=self.zeros,
            external_torque=self.zeros, ipo_position=self.q))))]
        if seq % self.diag_every == 0:
            d = self.diag
            d.q[:] = self.q
            d.dq[:] = self.dq
            d.tau[:] = 5.0 * np.sin(w * t + 2.0 * self.phase)
            d.scaling[:] = 1.0
            d.task_error[:] = 0.01 * abs(math.sin(w * t))
            for i in self.rs.position_tasks:
                d.waypoint[i] = 0.0
                d.target[i] = (0.55, 0.08 * math.cos(1.5 * t), 0.45 + 0.08 * math.sin(1.5 * t))
            d.active[:] = (seq // self.diag_every) % 2
            out.append(("diag", self.key_diag, bytes(d.encode(
                seq=seq, stamp_ns=round(t * 1e9), session_state=int(SessionState.COMMANDING_ACTIVE),
                quality=int(ConnectionQuality.EXCELLENT), flags=int(DiagFlags.COMMANDING), iterations=1,
                counters=(0,) * len(COUNTERS), times=(t, 150.0, 300.0, 400.0, 600.0, 0.1)))))
        return out


def feed(node: MonitorNode, seconds: float, *, sample_s: float = 10.0,
         on_sample: Callable[[float, int], None] | None = None) -> FeedResult:
    """Feed ``seconds`` [s] of robot time of every robot of ``node``'s cell into it.

    The node's output must be open (`MonitorNode._open_output`); the buffers are sent and the
    recording flushed at the end (the stream stays connected).

    Args:
        node: The monitor.
        seconds: Robot time to feed [s] (> 0).
        sample_s: RSS sampling period [s of robot time] (> 0).
        on_sample: Called with ``(robot time [s], RSS [KiB])`` at each sample.

    Returns:
        The RSS samples and counts.

    Raises:
        PhriError: ``seconds`` or ``sample_s`` not positive, or robots of different periods.
    """
    if not (seconds > 0.0 and sample_s > 0.0):
        raise PhriError(f"feed: seconds and sample_s must be > 0, got {seconds}, {sample_s}")
    robots = [_RobotFeed(rs) for rs in node.robots.values()]
    dts = {r.rs.dt for r in robots}
    if len(dts) != 1:
        raise PhriError(f"feed: expected one control period for every robot, got {sorted(dts)}")
    dt = dts.pop()
    cycles = round(seconds / dt)
    every = max(1, round(sample_s / dt))
    result = FeedResult(seconds=cycles * dt)
    wall0 = time.perf_counter()
    for seq in range(cycles + 1):
        if seq % every == 0:
            sample = (seq * dt, rss_kib())
            result.samples.append(sample)
            if on_sample is not None:
                on_sample(*sample)
        if seq == cycles:
            break
        for r in robots:
            for topic, key, payload in r.messages(seq):
                node.handle(topic, key, payload)
                result.messages += 1
    node.flush()
    result.wall_s = time.perf_counter() - wall0
    result.flushes = node.flushes
    if node.output == "rrd" and node.rrd.exists():
        result.rrd_bytes = node.rrd.stat().st_size
    return result


def run(cell: CellConfig, seconds: float, *, sample_s: float = 10.0, rrd: Path | None = None,
        on_sample: Callable[[float, int], None] | None = None) -> FeedResult:
    """Build the monitor of ``cell`` writing ``rrd`` (None: a temporary file), feed it, close it.

    Args:
        cell: The cell.
        seconds: Robot time to feed [s].
        sample_s: RSS sampling period [s of robot time].
        rrd: Recording file (None: in a temporary folder, removed afterwards).
        on_sample: Called with ``(robot time [s], RSS [KiB])`` at each sample.
    """
    with tempfile.TemporaryDirectory(prefix="phri_feed_") as tmp:
        node = MonitorNode(cell, output="rrd", rrd=rrd if rrd is not None else Path(tmp) / "feed.rrd")
        node._open_output()
        try:
            return feed(node, seconds, sample_s=sample_s, on_sample=on_sample)
        finally:
            node.stream.disconnect()


def main(argv: list[str] | None = None) -> int:
    """Command line: feed a cell's monitor, print the RSS samples (or JSON) and the growth."""
    ap = argparse.ArgumentParser(prog="python -m service.monitor.feed", description=__doc__.split("\n")[0])
    ap.add_argument("cell", nargs="?", type=Path, default=DEFAULT_CELL,
                    help="cell YAML (default: the default cell)")
    ap.add_argument("--seconds", type=float, default=600.0, help="robot time to feed [s] (default 600)")
    ap.add_argument("--sample", type=float, default=10.0, help="RSS sampling period [s of robot time]")
    ap.add_argument("--warm", type=float, default=60.0, help="growth is reported from this robot time [s]")
    ap.add_argument("--rrd", type=Path, default=None, help="keep the recording here")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    cell = load_cell(args.cell)

    def show(t: float, r: int) -> None:
        if not args.json:
            print(f"  t = {t:7.1f} s   RSS {r / 1024:7.1f} MiB", flush=True)

    res = run(cell, args.seconds, sample_s=args.sample, rrd=args.rrd, on_sample=show)
    if args.json:
        print(json.dumps(res.as_dict()))
        return 0
    warm = min(args.warm, res.seconds / 2)
    print(f"fed {res.seconds:.0f} s of robot time ({res.messages} messages) in {res.wall_s:.1f} s; "
          f"recording {res.rrd_bytes / 2**20:.1f} MiB, {res.flushes} flushes")
    print(f"RSS growth {warm:.0f} s -> end: {res.growth_pct(warm):+.2f} %, "
          f"slope {res.slope_mib_per_min(warm):+.3f} MiB/min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
