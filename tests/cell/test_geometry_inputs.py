"""The geometry process's inputs: one channel for every robot's states, read by its main thread."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from cell_helpers import state_bytes
from two_robots import write_two_cell

from geometry.node import GeometryNode
from service.bus.keys import all_states
from service.config.cell import load_cell
from service.errors import ConfigError


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class _Sample:
    key_expr: str
    payload: _Payload


def _node(tmp_path: Path, spin: float = 0.0) -> GeometryNode:
    path = write_two_cell(tmp_path)
    cell = yaml.safe_load(path.read_text(encoding="utf-8"))
    cell["geometry"]["spin"] = spin
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return GeometryNode(load_cell(path))


def test_states_of_scene_robots_are_taken_and_others_counted_and_ignored(tmp_path):
    node = _node(tmp_path, 0.002)
    assert node.cfg.spin == 0.002
    assert all_states(node.cell.name) == "two/*/fri/state"
    for name, rs in node.robots.items():
        assert rs.setup.keys.state == f"two/{name}/fri/state"
    r1 = node.robots["r1"]
    q = np.full(7, 0.1)
    node._receive(_Sample("two/r1/fri/state", _Payload(state_bytes(5, q, r1.setup.id))), 1.0)
    assert r1.seq == 5 and r1.fresh and r1.arrival == 1.0 and np.array_equal(r1.q, q)
    assert node.robots["r2"].seq == -1 and node.stats.accepted == 1
    node._receive(_Sample("two/r1/fri/state", _Payload(b"not a state")), 0.0)
    assert sum(node.stats.rejected.values()) == 1 and node.other_states == 0  # decoded, refused
    node._receive(_Sample("two/r9/fri/state", _Payload(b"anything")), 0.0)
    assert sum(node.stats.rejected.values()) == 1 and node.other_states == 1
    assert node.status()["other_states"] == 1


def test_spin_longer_than_the_housekeeping_period_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="spin"):
        _node(tmp_path, 0.01)
