"""The ch. 3 comparison measures against hand computations and analytic values."""

import math
from pathlib import Path

import numpy as np
import pytest

from service.config.scenario import load_scenario
from service.errors import PhriError, ShapeError
from service.scenario.recording import Recording
from service.scenario.thesis.ch3 import (
    JointLimitSet,
    high_frequency_rms,
    metrics_table,
    run_metrics,
    scenario_limits,
    torque_rate,
    velocity_reversals,
)

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "configs" / "scenarios"
TABLE_3_1_Q = np.radians([170, 120, 170, 120, 170, 120, 175])
TABLE_3_1_V = np.radians([100, 110, 100, 130, 130, 180, 180])


def test_torque_rate_by_hand():
    tau = np.array([[0.0, 0.0], [1.0, -2.0], [3.0, -2.0]])
    np.testing.assert_allclose(torque_rate(tau, 0.5), [[2.0, 4.0], [4.0, 0.0]])
    assert torque_rate(tau[:1], 0.5).shape == (0, 2)
    with pytest.raises(ShapeError):
        torque_rate(np.zeros(3), 0.5)


@pytest.mark.parametrize("amplitude", [0.0, 0.2, 3.0])
def test_high_frequency_rms_of_sines_is_amplitude_over_root_two(amplitude):
    dt = 0.005
    t = np.arange(0.0, 10.0, dt)
    # A trend and a slow sine (0.5 Hz, below the cut-off) must not count; a 20 Hz sine counts
    # with its RMS A/√2 (both frequencies fall on FFT bins of the 10 s window).
    slow = 4.0 + 0.3 * t + 2.0 * np.sin(2 * np.pi * 0.5 * t)
    x = np.column_stack([slow + amplitude * np.sin(2 * np.pi * 20.0 * t), slow])
    rms = high_frequency_rms(x, dt, cutoff_hz=2.0)
    assert rms[0] == pytest.approx(amplitude / math.sqrt(2.0), abs=0.01)
    assert rms[1] < 0.01


def test_high_frequency_rms_matches_parseval():
    rng = np.random.default_rng(3)
    dt = 0.005
    x = rng.normal(size=(4000, 3))
    x -= x[:1] + (x[-1:] - x[:1]) * np.linspace(0.0, 1.0, len(x))[:, None]  # already detrended
    X = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(len(x), dt)
    keep = f > 2.0
    # One-sided spectrum of an even-length real signal: every kept bin counts twice except the
    # Nyquist bin.
    w = np.where(np.isclose(f, 0.5 / dt), 1.0, 2.0)
    energy = (w[keep, None] * np.abs(X[keep]) ** 2).sum(axis=0) / len(x) ** 2
    np.testing.assert_allclose(high_frequency_rms(x, dt, 2.0), np.sqrt(energy), rtol=1e-10)


def test_velocity_reversals_with_hysteresis():
    d = math.radians
    dq = np.array([[d(v), d(0.3 * v)] for v in (0.5, 2.0, 2.0, -0.5, -2.0, 0.2, 3.0, -3.0)])
    np.testing.assert_array_equal(velocity_reversals(dq), [3.0, 0.0])
    noise = d(0.9) * np.sin(np.arange(100.0))[:, None]
    assert velocity_reversals(noise).sum() == 0.0
    with pytest.raises(PhriError, match="threshold"):
        velocity_reversals(dq, threshold=0.0)


def _recording(q, dq, tau, err):
    rec = Recording(len(q))
    for k in range(len(q)):
        row = rec.begin_row()
        rec.put(row, "t", 0.01 * k)
        rec.put(row, "truth/q", q[k])
        rec.put(row, "truth/dq", dq[k])
        rec.put(row, "truth/tau_motor", tau[k])
        rec.put(row, "command/tau", tau[k] - 1.0)
        rec.put(row, "task/main/error", err[k])
    return rec


def test_run_metrics_by_hand():
    q = np.array([[0.0, 0.0], [1.02, 0.0], [0.5, -1.5]])
    dq = np.array([[0.0, 0.0], [2.2, 0.0], [0.0, -4.0]])
    tau = np.array([[0.0, 5.0], [0.3, 5.0], [0.3, 2.0]])
    err = np.array([[0.0, 0.0, 0.0], [0.003, 0.004, 0.0], [0.0, 0.0, 0.0]])
    ref = JointLimitSet(np.array([-1.0, -1.0]), np.array([1.0, 1.0]), np.array([-2.0, -3.0]),
                        np.array([2.0, 3.0]), "test")
    phys = JointLimitSet(np.array([-2.0, -1.2]), np.array([2.0, 1.2]), -np.ones(2), np.ones(2), "phys")
    m = run_metrics(_recording(q, dq, tau, err), 0.01, ref, phys, task="main")
    assert m["position_violation_rel"] == pytest.approx(0.5 / 2.0)  # joint 2: 0.5 past -1, range 2
    assert m["position_violation_deg"] == pytest.approx(math.degrees(0.5))
    assert m["velocity_violation_rel"] == pytest.approx(1.0 / 3.0)  # joint 2: -4 vs -3
    assert m["physical_position_violation_rel"] == pytest.approx(0.3 / 2.4)
    assert m["min_distance_to_physical_limit_deg"] == pytest.approx(np.degrees([2.0 - 1.02, -0.3]))
    assert m["peak_torque_rate_nm_s"] == pytest.approx(300.0)
    assert m["peak_torque_rate_joint"] == 2
    assert m["peak_torque_rate_per_joint_nm_s"] == pytest.approx([30.0, 300.0])
    assert m["peak_overlay_torque_nm"] == pytest.approx([1.0, 4.0])
    assert m["tracking_max_mm"] == pytest.approx(5.0)
    assert m["tracking_rms_mm"] == pytest.approx(5.0 / math.sqrt(3.0))
    assert m["velocity_reversals"] == 0
    late = run_metrics(_recording(q, dq, tau, err), 0.01, ref, phys, task="main", t_from=0.015)
    assert late["peak_torque_rate_nm_s"] == pytest.approx(0.0)
    table = metrics_table({"a": {**m, "method": "M", "peak_overlay_max_nm": 4.0}})
    lines = table.splitlines()
    assert len(lines) == 3 and lines[2].startswith("| a | M | 300 | 2 |")


def test_scenario_limits_of_the_ch3_configs():
    rho0 = math.radians(10.0)
    cfg, robot = load_scenario(SCENARIOS / "ch3_circle_firas.yaml")
    enforced, physical = scenario_limits(cfg, robot)
    assert enforced is not None and enforced.source == "firas critical zone"
    np.testing.assert_allclose(physical.q_max, TABLE_3_1_Q)
    np.testing.assert_allclose(enforced.q_max, TABLE_3_1_Q - rho0)
    np.testing.assert_allclose(enforced.q_min, -TABLE_3_1_Q + rho0)
    assert np.isinf(enforced.v_max).all()
    cfg, robot = load_scenario(SCENARIOS / "ch3_circle_sjs.yaml")
    enforced, physical = scenario_limits(cfg, robot)
    assert enforced is not None and enforced.source == "constraint joint_limits"
    np.testing.assert_allclose(enforced.q_max, TABLE_3_1_Q - rho0)  # ch. 3.3: q_max = q̄ - ρ0
    np.testing.assert_allclose(enforced.v_max, TABLE_3_1_V)
    np.testing.assert_allclose(enforced.v_min, -TABLE_3_1_V)
    np.testing.assert_allclose(physical.q_max, TABLE_3_1_Q)  # the iiwa's hardware range
    cfg, robot = load_scenario(SCENARIOS / "ch3_velocity_circle_sjs.yaml")
    enforced, _ = scenario_limits(cfg, robot)
    assert enforced is not None
    np.testing.assert_allclose(np.degrees(enforced.v_max), [100, 10, 15, 130, 130, 180, 180])  # Table 3.2
