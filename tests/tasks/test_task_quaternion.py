"""Quaternion error: sign safety, small angles, 180°, agreement with pinocchio's SO(3) log."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from service.tasks.quaternion import (
    matrix_from_rpy,
    orientation_error,
    quat_exp,
    quat_from_matrix,
    quat_log,
    quat_multiply,
    quat_to_matrix,
)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_matrix(q / np.linalg.norm(q))


def test_matrix_round_trip_and_pinocchio() -> None:
    rng = np.random.default_rng(30)
    for _ in range(200):
        R = _random_rotation(rng)
        q = quat_from_matrix(R)
        assert q[0] >= 0.0
        np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-14)
        qp = pin.Quaternion(R)  # coeffs x, y, z, w
        ref = np.array([qp.w, qp.x, qp.y, qp.z])
        ref *= np.sign(ref[0]) or 1.0
        np.testing.assert_allclose(q, ref, atol=1e-14)


def test_error_equals_so3_log_and_is_sign_safe() -> None:
    rng = np.random.default_rng(31)
    worst = 0.0
    for _ in range(300):
        R, Rd = _random_rotation(rng), _random_rotation(rng)
        q, qd = quat_from_matrix(R), quat_from_matrix(Rd)
        e = orientation_error(qd, q)
        assert np.linalg.norm(e) <= math.pi + 1e-12
        worst = max(worst, float(np.abs(e - pin.log3(Rd @ R.T)).max()))
        for a, b in ((-qd, q), (qd, -q), (-qd, -q)):
            np.testing.assert_allclose(orientation_error(a, b), e, atol=1e-15)
        # exp(e) R = R_d
        np.testing.assert_allclose(pin.exp3(e) @ R, Rd, atol=1e-12)
    print(f"max |e - log3(R_d Rᵀ)| = {worst:.2e}")
    assert worst < 1e-10  # near 180° both logs lose a few digits


def test_small_angle_equals_rotation_vector() -> None:
    rng = np.random.default_rng(32)
    R = _random_rotation(rng)
    for size in (1e-3, 1e-7, 1e-10, 1e-14):
        w = size * rng.normal(size=3)
        Rd = pin.exp3(w) @ R
        e = orientation_error(quat_from_matrix(Rd), quat_from_matrix(R))
        assert np.all(np.isfinite(e))
        np.testing.assert_allclose(e, w, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(quat_log(np.array([1.0, 0.0, 0.0, 0.0])), np.zeros(3))
    np.testing.assert_array_equal(quat_log(np.array([-1.0, 0.0, 0.0, 0.0])), np.zeros(3))


def test_half_turn() -> None:
    for axis in (np.array([0.0, 0.0, 1.0]), np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25)):
        q_pi = np.concatenate([[0.0], axis])
        e = quat_log(q_pi)
        np.testing.assert_allclose(np.linalg.norm(e), math.pi, atol=1e-15)
        np.testing.assert_allclose(pin.exp3(e), quat_to_matrix(q_pi), atol=1e-14)
        # both signs of a half-turn quaternion are the same rotation: same (canonical) error
        np.testing.assert_array_equal(quat_log(-q_pi), e)
        # just beyond 180° the shortest path flips to the other side
        e_in = quat_log(quat_exp((math.pi - 1e-6) * axis))
        e_out = quat_log(quat_exp((math.pi + 1e-6) * axis))
        np.testing.assert_allclose(e_in, (math.pi - 1e-6) * axis, atol=1e-12)
        np.testing.assert_allclose(e_out, -(math.pi - 1e-6) * axis, atol=1e-12)
    # a rotation matrix of exactly 180° about x
    R = matrix_from_rpy(np.array([math.pi, 0.0, 0.0]))
    e = orientation_error(quat_from_matrix(R), np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.abs(e), [math.pi, 0.0, 0.0], atol=1e-12)


def test_rpy_and_product_conventions() -> None:
    rpy = np.array([0.3, -0.4, 1.1])
    R = matrix_from_rpy(rpy)
    np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(rpy), atol=1e-15)
    a, b = quat_exp(np.array([0.1, 0.2, 0.3])), quat_exp(np.array([-0.5, 0.0, 0.7]))
    np.testing.assert_allclose(
        quat_to_matrix(quat_multiply(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-15
    )
