import numpy as np
import pytest

from service.scenario.evaluation import limit_metrics
from service.scenario.recording import Recording


def test_limit_metrics_against_hand_computation():
    x = np.array([[0.0, 0.5], [1.1, -0.2], [0.9, -0.6]])
    dx = np.array([[0.0, 2.2], [1.0, 0.0], [-3.0, 0.0]])
    ddx = np.array([[0.0, 0.0], [12.0, 0.0], [0.0, -5.0]])
    lo, hi = np.array([-1.0, -0.5]), np.array([1.0, 0.5])
    m = limit_metrics(x, dx, ddx, lo, hi, np.array([2.0, 2.0]), np.array([10.0, 10.0]))
    assert m["position_max_violation"] == pytest.approx(0.1)
    assert m["position_max_violation_rel"] == pytest.approx(max(0.1 / 2.0, 0.1 / 1.0))
    assert m["velocity_max_violation_rel"] == pytest.approx(0.5)
    assert m["acceleration_max_violation_rel"] == pytest.approx(0.2)


def test_limit_metrics_zero_inside_and_one_sided_rows():
    x = np.array([[0.1], [0.2]])
    m = limit_metrics(x, np.zeros((2, 1)), None, np.array([-np.inf]), np.array([0.5]),
                      np.array([np.inf]), None)
    assert m == {"position_max_violation": 0.0, "position_max_violation_rel": 0.0,
                 "velocity_max_violation_rel": 0.0, "acceleration_max_violation_rel": 0.0}
    m = limit_metrics(np.array([[0.7]]), np.zeros((1, 1)), None, np.array([-np.inf]), np.array([0.5]),
                      np.array([np.inf]), None)
    assert m["position_max_violation"] == pytest.approx(0.2)
    assert m["position_max_violation_rel"] == pytest.approx(0.2 / 0.5)


def test_recording_roundtrip(tmp_path):
    rec = Recording(3)
    for k in range(2):
        r = rec.begin_row()
        rec.put(r, "t", 0.1 * k)
        rec.put(r, "q", np.arange(3) + k)
    rec.save(tmp_path / "s.npz")
    back = Recording.load(tmp_path / "s.npz")
    np.testing.assert_array_equal(back["q"], [[0, 1, 2], [1, 2, 3]])
    assert back.rows == 2
    with pytest.raises(IndexError):
        rec.begin_row()
        rec.begin_row()
