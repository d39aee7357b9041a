"""The robot's FRI grading of a bare link: what a ping-pong with no robot behind it would score.

A floor of the cell benchmark (`tools/bench_cell.py`, ``udp_fri``) answers the robot's states with
nothing but a socket and a fixed amount of work. Graded here exactly as the emulated robot grades
a controller (`FriSession`, the driver's `QualityConfig`), its late, missed and session-ending
cycles are those the host alone causes: a cell cannot do better on the same machine.
"""

from __future__ import annotations

from typing import Any

from drivers.fri.protocol import SessionState
from drivers.mujoco_fri.config import QualityConfig
from drivers.mujoco_fri.session import FriSession, ReplyGrade


class LinkSession:
    """An FRI session over a bare link that re-enters commanding as soon as the robot allows.

    Every cycle takes the latency of the reply to that cycle's state (or none) and how many
    replies to earlier states arrived in it. The session connects at once, requests commanding
    whenever it is MONITORING_READY (as the driver's ``auto_command`` does after a stop) and
    counts the commanding sessions that ended.

    Args:
        cfg: The robot's quality grading (window, thresholds, late fraction).
        dt: Send period [s].

    Attributes:
        cycles: Cycles graded.
        late: Late replies, counted as the robot counts them: a reply later than
            ``cfg.late_fraction · dt`` and every reply to an earlier state.
        missed: Cycles without any reply.
        stale: Replies to an earlier state.
        drops: Commanding sessions that ended (each a STOP1 of the robot).
        commanding_cycles: Cycles spent in COMMANDING_ACTIVE.
        reasons: The reason of each drop, in order (at most 100 kept).
    """

    def __init__(self, cfg: QualityConfig, dt: float) -> None:
        self._late_after = cfg.late_fraction * dt
        self._session = FriSession(cfg, dt, lambda kind, detail: None)
        self._session.connect()
        self.cycles = self.late = self.missed = self.stale = self.drops = self.commanding_cycles = 0
        self.reasons: list[str] = []

    @property
    def state(self) -> SessionState:
        """The session's state after the last cycle."""
        return self._session.state

    def cycle(self, latency: float | None, stale: int = 0) -> None:
        """Grade one send cycle and advance the session.

        Args:
            latency: Time from the state's send to its reply's arrival [s], None if no reply
                to this state arrived within the cycle.
            stale: Replies to earlier states that arrived in this cycle.
        """
        self.stale += stale
        self.late += stale
        if latency is not None and latency <= self._late_after:
            grade = ReplyGrade.OK
        elif latency is not None or stale:
            grade = ReplyGrade.LATE
            if latency is not None:
                self.late += 1
        else:
            grade = ReplyGrade.MISSED
            self.missed += 1
        self.cycles += 1
        s = self._session
        res = s.end_cycle(grade, latency is not None or stale > 0, wait_ok=True)
        if res.ended_commanding:
            self.drops += 1
            if len(self.reasons) < 100:
                self.reasons.append(res.reason)
        if s.state == SessionState.IDLE:
            s.connect()
        elif s.state == SessionState.MONITORING_READY:
            s.request_commanding()
        if s.commanding:
            self.commanding_cycles += 1

    def summary(self) -> dict[str, Any]:
        """Counts and fractions of the cycles graded so far (JSON-ready)."""
        n = max(1, self.cycles)
        return {"cycles": self.cycles, "late_fraction": self.late / n, "missed_fraction": self.missed / n,
                "stale_replies": self.stale, "session_drops": self.drops,
                "commanding_fraction": self.commanding_cycles / n, "drop_reasons": self.reasons[:10]}
