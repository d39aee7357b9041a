"""Robot 1's critical points are judged on the controller's own clock in every session."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from two_robots import write_two_cell

from service.config.cell import load_cell, load_robot_setup
from service.constraints.bus_source import BusCriticalPointSource


class _NoSamples:
    def poll(self) -> None:
        return None


@dataclass
class _Points:
    m: int
    rows: np.ndarray
    seq: int
    t_state: float
    unpaired: bool = False


@dataclass
class _State:
    time: float
    seq: int


def test_points_fed_between_two_sessions_use_the_first_sessions_origin(tmp_path: Path) -> None:
    """A new commanding session keeps controller time running from the first one (`Controller.time_of`).

    Fed while not commanding, the points' origin must be that same instant, or the first cycle of
    the next session judges fresh points as old by the whole time since the first session.
    """
    from service.nodes.controller_node import ControllerNode

    cell = load_cell(write_two_cell(tmp_path))
    node = ControllerNode(cell, load_robot_setup(cell, "r1"))
    node._cp_inbox, node._cp_watch = _NoSamples(), object()  # type: ignore[assignment]
    src = next(c.source for c in node._bus_obstacles() if isinstance(c.source, BusCriticalPointSource))
    rows = np.zeros((len(src.pairs), src._rows.shape[1]))
    node.ctrl._t0 = 2.0  # the first session began at robot time 2 s; now between sessions
    assert not node.ctrl.commanding
    node._cp_newest = _Points(len(src.pairs), rows, seq=5000, t_state=6.999)  # type: ignore[assignment]
    node._feed_geometry(None, _State(time=7.0, seq=5001))  # type: ignore[arg-type]
    assert src.origin == 2.0
    assert abs(src.data_time() - 4.999) < 1e-12  # the controller's time of that state
