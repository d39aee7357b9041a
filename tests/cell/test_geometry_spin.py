"""The geometry process's wait for the next state: polled for `GeometryConfig.spin`, then blocking."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import yaml
from two_robots import write_two_cell

from geometry.node import GeometryNode
from service.config.cell import load_cell
from service.errors import ConfigError


def _node(tmp_path: Path, spin: float) -> GeometryNode:
    path = write_two_cell(tmp_path)
    cell = yaml.safe_load(path.read_text(encoding="utf-8"))
    cell["geometry"]["spin"] = spin
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return GeometryNode(load_cell(path))


@pytest.mark.parametrize("spin", [0.0, 0.002])
def test_a_state_that_arrives_while_waiting_is_taken_and_an_empty_wait_ends_on_time(tmp_path, spin):
    node = _node(tmp_path, spin)
    assert node.cfg.spin == spin
    item = ("r1", b"state")
    for delay in (0.0005, 0.004):  # during the poll, and after it (blocking)
        timer = threading.Timer(delay, node._queue.put, args=(item,))
        timer.start()
        t0 = time.perf_counter()
        got = node._next_state(0.05)
        took = time.perf_counter() - t0
        timer.join()
        assert got == item, delay
        assert took < 0.045, (delay, took)  # taken on arrival, not at the end of the wait
    t0 = time.perf_counter()
    assert node._next_state(0.01) is None
    took = time.perf_counter() - t0
    assert 0.0095 <= took < 0.04, took  # the whole wait, polled or not, and no more


def test_spin_longer_than_the_housekeeping_period_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="spin"):
        _node(tmp_path, 0.01)
