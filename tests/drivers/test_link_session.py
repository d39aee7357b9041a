"""The robot's grading of a bare link (the ``udp_fri`` floor of the cell benchmark)."""

from __future__ import annotations

import pytest

from drivers.fri.protocol import SessionState
from drivers.mujoco_fri.config import QualityConfig
from drivers.mujoco_fri.link_session import LinkSession

DT = 1e-3
ON_TIME = 0.2e-3


def commanding() -> LinkSession:
    """A link that answered every state on time until it commands."""
    s = LinkSession(QualityConfig(), DT)
    for _ in range(200):
        s.cycle(ON_TIME)
    assert s.state == SessionState.COMMANDING_ACTIVE
    return s


def test_on_time_replies_reach_commanding_after_the_window_fills_and_never_drop():
    s = LinkSession(QualityConfig(), DT)
    n = 0
    while s.state != SessionState.COMMANDING_ACTIVE:
        s.cycle(ON_TIME)
        n += 1
    # the window starts with 100 missed cycles: GOOD after 95 on time (5 bad left), MONITORING_READY
    # after 10 GOOD cycles, then COMMANDING_WAIT and one valid command
    assert n == 95 + 9 + 1
    for _ in range(5000):
        s.cycle(ON_TIME)
    sm = s.summary()
    assert sm["session_drops"] == 0 and sm["late_fraction"] == 0 and sm["missed_fraction"] == 0


@pytest.mark.parametrize(("outage", "drops"), [(5, 0), (6, 1), (30, 1)])
def test_an_outage_of_more_than_five_states_ends_the_session_once(outage, drops):
    s = commanding()
    for _ in range(outage):
        s.cycle(None)
    for _ in range(300):
        s.cycle(ON_TIME)
    assert s.drops == drops and s.missed == outage
    assert s.state == SessionState.COMMANDING_ACTIVE  # back in command once the window cleared


def test_late_is_judged_against_half_the_period_and_six_in_a_window_drop():
    s = commanding()
    for _ in range(6):
        s.cycle(0.5e-3)  # exactly the threshold: on time
    assert s.late == 0 and s.drops == 0
    for _ in range(5):
        s.cycle(0.51e-3)
        for _ in range(10):
            s.cycle(ON_TIME)
    assert s.late == 5 and s.drops == 0
    s.cycle(0.9e-3)  # the sixth late reply within 100 cycles
    assert s.late == 6 and s.drops == 1
    assert "quality" in s.reasons[0]


def test_stale_replies_count_late_as_the_robot_counts_them_and_grade_the_cycle_late_not_missed():
    s = commanding()
    s.cycle(None, stale=2)
    assert (s.late, s.missed, s.stale) == (2, 0, 2)
    s.cycle(ON_TIME, stale=1)  # on time beside a stale one: the cycle is OK, the stale reply late
    assert (s.late, s.missed, s.stale) == (3, 0, 3)
    for _ in range(3):
        s.cycle(None, stale=1)
    assert s.drops == 0  # four LATE cycles in the window
    s.cycle(None, stale=1)
    s.cycle(0.6e-3)
    assert s.drops == 1 and s.late == 8


def test_silence_for_the_idle_timeout_falls_to_idle_and_the_link_reconnects():
    cfg = QualityConfig()
    s = commanding()
    for _ in range(round(cfg.idle_timeout / DT)):
        s.cycle(None)
    assert s.drops == 1
    assert s.state == SessionState.MONITORING_WAIT  # reconnected at once
    for _ in range(200):
        s.cycle(ON_TIME)
    assert s.state == SessionState.COMMANDING_ACTIVE and s.drops == 1
