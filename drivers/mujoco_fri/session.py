"""The FRI session state machine and the connection-quality grading of the robot.

The robot grades every send cycle by the client's reply (`ReplyGrade`), keeps the grades of the
last ``window`` cycles, and derives the connection quality from their bad fraction. The session
walks IDLE -> MONITORING_WAIT (client connected) -> MONITORING_READY (quality >= GOOD for
``ready_cycles``) -> COMMANDING_WAIT (the robot application starts the overlay) ->
COMMANDING_ACTIVE (the client's commands match the measured position). A quality drop below GOOD
in a READY or commanding state falls back to MONITORING_WAIT; no reply at all for ``idle_timeout``
falls back to IDLE. The robot stops (STOP1) when commanding ends this way; the session only
reports it (`CycleResult.ended_commanding`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

from drivers.fri.protocol import ConnectionQuality, SessionState
from drivers.mujoco_fri.config import QualityConfig
from service.errors import PhriError


class SessionError(PhriError):
    """The FRI session cannot do what was asked (e.g. not commanding within a cycle budget)."""


class ReplyGrade(IntEnum):
    """How the client answered one send cycle."""

    OK = 0
    LATE = 1
    INVALID = 2
    MISSED = 3


class QualityGrader:
    """Connection quality from the reply grades of a sliding window of cycles.

    Args:
        cfg: Window length and thresholds.
    """

    def __init__(self, cfg: QualityConfig) -> None:
        self._cfg = cfg
        self._ring = [ReplyGrade.MISSED] * cfg.window
        self._pos = 0
        self._late = 0
        self._bad = cfg.window
        self.quality = ConnectionQuality.POOR

    def fill(self, grade: ReplyGrade) -> None:
        """Set every cycle of the window to ``grade`` (MISSED when a client connects)."""
        n = self._cfg.window
        self._ring = [grade] * n
        self._pos = 0
        self._late = n if grade == ReplyGrade.LATE else 0
        self._bad = n if grade in (ReplyGrade.INVALID, ReplyGrade.MISSED) else 0
        self.quality = self._grade()

    @property
    def bad_fraction(self) -> float:
        """Weighted fraction of bad cycles in the window, in [0, 1]."""
        return (self._late * self._cfg.late_weight + self._bad) / self._cfg.window

    def push(self, grade: ReplyGrade) -> ConnectionQuality:
        """Add one cycle's grade (dropping the oldest) and return the new quality."""
        old = self._ring[self._pos]
        if old == ReplyGrade.LATE:
            self._late -= 1
        elif old != ReplyGrade.OK:
            self._bad -= 1
        if grade == ReplyGrade.LATE:
            self._late += 1
        elif grade != ReplyGrade.OK:
            self._bad += 1
        self._ring[self._pos] = grade
        self._pos = (self._pos + 1) % self._cfg.window
        self.quality = self._grade()
        return self.quality

    def _grade(self) -> ConnectionQuality:
        f = self.bad_fraction
        c = self._cfg
        eps = 1e-12
        if f <= c.excellent_max + eps:
            return ConnectionQuality.EXCELLENT
        if f <= c.good_max + eps:
            return ConnectionQuality.GOOD
        if f <= c.fair_max + eps:
            return ConnectionQuality.FAIR
        return ConnectionQuality.POOR


@dataclass(frozen=True, slots=True)
class CycleResult:
    """What one cycle did to the session.

    Attributes:
        ended_commanding: The session left COMMANDING_ACTIVE this cycle (the robot must stop).
        became_active: The session entered COMMANDING_ACTIVE this cycle.
        reason: Why the session changed state ("" if it did not).
    """

    ended_commanding: bool = False
    became_active: bool = False
    reason: str = ""


_NOTHING = CycleResult()

EventSink = Callable[[str, str], None]
"""Receives ``(kind, detail)`` of each event."""


class FriSession:
    """The robot's side of an FRI session.

    Args:
        cfg: Quality grading and session timing.
        dt: Send period [s].
        log: Called with ``(kind, detail)`` on every transition.
    """

    def __init__(self, cfg: QualityConfig, dt: float, log: EventSink) -> None:
        self._cfg = cfg
        self._log = log
        self._grader = QualityGrader(cfg)
        self._idle_cycles = max(1, round(cfg.idle_timeout / dt))
        self.state = SessionState.IDLE
        self._good_run = 0
        self._wait_run = 0
        self._silent = 0

    @property
    def quality(self) -> ConnectionQuality:
        """Current connection quality (POOR while IDLE)."""
        if self.state == SessionState.IDLE:
            return ConnectionQuality.POOR
        return self._grader.quality

    @property
    def bad_fraction(self) -> float:
        """Weighted bad-cycle fraction of the quality window."""
        return self._grader.bad_fraction

    @property
    def commanding(self) -> bool:
        """True in COMMANDING_ACTIVE."""
        return self.state == SessionState.COMMANDING_ACTIVE

    def reset(self) -> None:
        """Back to IDLE without logging (robot reset)."""
        self.state = SessionState.IDLE
        self._grader.fill(ReplyGrade.MISSED)
        self._good_run = self._wait_run = self._silent = 0

    def _go(self, new: SessionState, reason: str) -> None:
        if new != self.state:
            self._log("session", f"{self.state.name}->{new.name}: {reason}")
            self.state = new
        if new in (SessionState.IDLE, SessionState.MONITORING_WAIT):
            self._good_run = 0
        self._wait_run = 0

    def connect(self) -> bool:
        """A client opens the session: IDLE -> MONITORING_WAIT; False if already connected."""
        if self.state != SessionState.IDLE:
            return False
        self._grader.fill(ReplyGrade.MISSED)
        self._silent = 0
        self._go(SessionState.MONITORING_WAIT, "client connected")
        return True

    def request_commanding(self) -> str:
        """The robot application starts the overlay: MONITORING_READY -> COMMANDING_WAIT.

        Returns:
            "" on success, else the reason it was refused.
        """
        if self.state != SessionState.MONITORING_READY:
            return f"session is {self.state.name}, needs MONITORING_READY"
        self._go(SessionState.COMMANDING_WAIT, "commanding requested")
        return ""

    def end(self, reason: str) -> bool:
        """Leave the commanding states (-> MONITORING_WAIT); True if it was COMMANDING_ACTIVE."""
        was_active = self.state == SessionState.COMMANDING_ACTIVE
        if self.state in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE):
            self._go(SessionState.MONITORING_WAIT, reason)
        return was_active

    def end_cycle(self, grade: ReplyGrade, replied: bool, wait_ok: bool) -> CycleResult:
        """Grade one finished send cycle and advance the state machine.

        Args:
            grade: How the client answered this cycle.
            replied: Any reply (even a rejected one) arrived this cycle.
            wait_ok: In COMMANDING_WAIT: this cycle's command was valid and close to the
                measured position.

        Returns:
            What changed.
        """
        if self.state == SessionState.IDLE:
            return _NOTHING
        quality = self._grader.push(grade)
        self._silent = 0 if replied else self._silent + 1
        was_active = self.state == SessionState.COMMANDING_ACTIVE
        if self._silent >= self._idle_cycles:
            reason = f"no reply for {self._silent} cycles"
            self._go(SessionState.IDLE, reason)
            return CycleResult(ended_commanding=was_active, reason=reason)
        good = quality >= ConnectionQuality.GOOD
        if not good and self.state >= SessionState.MONITORING_READY:
            reason = f"quality {quality.name} (bad fraction {self.bad_fraction:.3f})"
            self._go(SessionState.MONITORING_WAIT, reason)
            return CycleResult(ended_commanding=was_active, reason=reason)
        if self.state == SessionState.MONITORING_WAIT:
            self._good_run = self._good_run + 1 if good else 0
            if self._good_run >= self._cfg.ready_cycles:
                self._go(SessionState.MONITORING_READY, f"quality {quality.name}")
                return CycleResult(reason="ready")
        elif self.state == SessionState.COMMANDING_WAIT:
            self._wait_run = self._wait_run + 1 if wait_ok else 0
            if self._wait_run >= self._cfg.wait_cycles:
                self._go(SessionState.COMMANDING_ACTIVE, "client commands the measured position")
                return CycleResult(became_active=True, reason="active")
        return _NOTHING
