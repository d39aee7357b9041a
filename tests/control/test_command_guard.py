import numpy as np

from service.control.command_guard import CommandGuard


def test_clamps_and_counts():
    g = CommandGuard(np.array([10.0, 5.0]))
    out = np.zeros(2)
    assert g.apply(np.array([12.0, -1.0]), np.zeros(2), out)
    np.testing.assert_array_equal(out, [10.0, -1.0])
    assert g.clamped == 1
    assert g.apply(np.array([1.0, -1.0]), np.zeros(2), out)
    assert g.clamped == 1


def test_non_finite_uses_bounded_fallback():
    g = CommandGuard(np.array([10.0, 5.0]))
    out = np.zeros(2)
    assert not g.apply(np.array([np.nan, 1.0]), np.array([3.0, -100.0]), out)
    np.testing.assert_array_equal(out, [3.0, -5.0])
    assert g.non_finite == 1
    assert not g.apply(np.array([np.inf, 1.0]), np.array([np.nan, 1.0]), out)
    np.testing.assert_array_equal(out, [0.0, 1.0])
