import math

import numpy as np
import pytest

from service.control.velocity import VelocityEstimator
from service.errors import ConfigError


def test_raw_difference_recovers_constant_velocity():
    dt = 1e-3
    est = VelocityEstimator(3, dt, math.inf)
    v = np.array([0.5, -1.0, 2.0])
    q = np.zeros(3)
    est.reset(q)
    for _ in range(5):
        q = q + v * dt
        out = est.update(q)
    np.testing.assert_allclose(out, v, rtol=1e-9)


def test_low_pass_matches_first_order_step_response():
    dt, fc = 1e-3, 20.0
    est = VelocityEstimator(1, dt, fc)
    est.reset(np.zeros(1))
    v = 1.0
    q = np.zeros(1)
    alpha = 1.0 - math.exp(-2 * math.pi * fc * dt)
    for k in range(1, 51):
        q = q + v * dt
        out = est.update(q)
        # discrete first-order response to a unit step: 1 - (1 - alpha)^k
        assert out[0] == pytest.approx(1.0 - (1.0 - alpha) ** k, rel=1e-9)


def test_rejects_bad_parameters():
    with pytest.raises(ConfigError, match="cutoff_hz"):
        VelocityEstimator(2, 1e-3, 0.0)
    with pytest.raises(ConfigError, match="dt"):
        VelocityEstimator(2, 0.0, 10.0)


def test_acceleration_hint_removes_half_period_lag():
    dt = 1e-3
    a = np.array([3.0, -2.0])
    v0 = np.array([0.1, 0.4])
    est_plain = VelocityEstimator(2, dt, math.inf)
    est_hint = VelocityEstimator(2, dt, math.inf)
    est_plain.reset(np.zeros(2), v0)
    est_hint.reset(np.zeros(2), v0)
    for k in range(1, 20):
        t = k * dt
        q = v0 * t + 0.5 * a * t**2
        plain = est_plain.update(q).copy()
        hinted = est_hint.update(q, a).copy()
    v_true = v0 + a * t
    np.testing.assert_allclose(hinted, v_true, atol=1e-12)
    # the plain difference is the velocity half a period earlier
    np.testing.assert_allclose(plain, v_true - a * dt / 2, atol=1e-12)
