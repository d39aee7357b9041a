"""``timing.spin_lead``: the controller predicts when the next state is due and polls only then."""

import math

import numpy as np
from cell_helpers import write_cell

from service.config.cell import load_cell, load_robot_setup
from service.nodes.controller_node import ControllerNode


def _node(tmp_path, lead=0.0003):
    cell = load_cell(write_cell(tmp_path, mode="realtime", timing={"spin_lead": lead}))
    return ControllerNode(cell, load_robot_setup(cell, None))


def test_next_state_is_predicted_from_the_earliest_arrival_phase(tmp_path):
    node = _node(tmp_path)
    dt = node.dt
    rng = np.random.default_rng(3)
    offset = 12.345  # the driver's clock against ours [s]
    delays = rng.uniform(60e-6, 400e-6, 300)  # hop latencies [s]
    for seq, d in enumerate(delays, start=100):
        node._track_phase(offset + seq * dt + d, seq)
        # the prediction is the next publication plus the fastest hop seen so far
        best = delays[: seq - 99].min()
        assert math.isclose(node._next_due, offset + (seq + 1) * dt + best, abs_tol=1e-9)


def test_a_counter_that_goes_back_starts_the_prediction_afresh(tmp_path):
    node = _node(tmp_path)
    dt = node.dt
    for seq in range(5000, 5100):
        node._track_phase(seq * dt + 1e-4, seq)
    # a new robot session: the counter restarts at 0 on the same clock (arrivals 5.1 s later)
    t0 = 5100 * dt
    node._track_phase(t0 + 2e-4, 0)
    assert math.isclose(node._next_due, t0 + dt + 2e-4, abs_tol=1e-9)
    node._track_phase(t0 + dt + 1.5e-4, 1)
    assert math.isclose(node._next_due, t0 + 2 * dt + 1.5e-4, abs_tol=1e-9)


def test_spin_lead_answers_from_the_main_loop_only_in_realtime(tmp_path):
    node = _node(tmp_path)
    assert node._lead == 0.0003
    cell = load_cell(write_cell(tmp_path / "ls", mode="lockstep", timing={"spin_lead": 0.0003}))
    assert ControllerNode(cell, load_robot_setup(cell, None))._lead == 0.0
