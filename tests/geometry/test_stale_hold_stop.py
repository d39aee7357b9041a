"""Old critical points (a geometry process that is down) in the closed loop of the two-iiwa cell,
in one process: robot 1 holds its rows (no approach towards the last known points), stops, and
avoids again once critical points return."""

from __future__ import annotations

import math

import numpy as np
from two_arms_inprocess import run_inprocess, shortest

from service.config.robot import RobotConfig
from service.constraints.critical_point import CriticalPoint, CriticalPointSource
from service.constraints.obstacle import ObstacleConstraint
from service.constraints.shaping import make_limits
from service.model.robot_model import RobotModel
from service.model.snapshot import ModelSnapshot

D_S = 0.04
MAX_AGE = 0.005
BRAKE_AFTER = 0.1


def test_old_data_holds_then_stops_and_fresh_data_resumes_the_avoidance() -> None:
    off, on = 450, 1000
    run = run_inprocess(1400, withhold=(off, on))
    speed = np.linalg.norm(run.dq1, axis=1)
    k_hold = int(np.argmax(run.conservative))
    k_stop = int(np.argmax(run.stopping))
    frozen = shortest(run, frozen_r2_at=off - 1)  # towards where robot 2 was last seen
    live = shortest(run)
    print(f"hold from cycle {k_hold} (age {run.data_age[k_hold] * 1e3:.1f} ms), "
          f"stop from cycle {k_stop} (age {run.data_age[k_stop] * 1e3:.1f} ms); "
          f"distance to robot 2's last pose {frozen[off]:.4f} m -> min {frozen[off:on].min():.4f} m; "
          f"joint speed at the hold {speed[k_hold]:.3f} rad/s, at the end of the outage "
          f"{speed[on - 1]:.4f} rad/s; after: min distance {live[on:].min():.4f} m, "
          f"max joint speed {speed[on:].max():.3f} rad/s; approach speed at the outage "
          f"{(frozen[off] - frozen[off + 1]) / 1e-3:.3f} m/s")
    # the held rows come at once when the data is older than max_age, the stop after brake_after
    # (the last data is of cycle off - 1; ages are robot-time differences, equal to the limit up to
    # rounding, so the switch comes within one cycle of the limit)
    assert abs(k_hold - (off - 1 + round(MAX_AGE * 1e3))) <= 1
    assert abs(k_stop - (off - 1 + round((MAX_AGE + BRAKE_AFTER) * 1e3))) <= 1
    assert run.conservative[k_hold:on].all() and not run.conservative[on:].any()
    assert not run.stopping[on:].any()
    # no approach towards the last known points (robot 1's own motion), the arm calm
    # (an approach under way goes on until noticed, then brakes with κ |a_min| = 0.9 * 4 m/s²)
    v0 = max((frozen[off] - frozen[off + 1]) / 1e-3, 0.0)
    allowance = v0 * MAX_AGE + v0**2 / (2 * 0.9 * 4.0) + 1e-3
    assert frozen[off:on].min() >= frozen[off] - allowance, (v0, allowance)
    assert speed[off:on].max() < 1.5  # (without joint limits the wrist whipped to 9.7 rad/s here)
    # stops: at rest well before the data returns
    assert speed[k_stop + 400:on].max() < 0.01
    # fresh data: the avoidance resumes and robot 1 moves on
    assert live[on:].min() >= D_S - 1e-3
    assert speed[on:].max() > 0.2
    assert run.failures == 0


class _Fixed(CriticalPointSource):
    """One pair: a point on link 6 against a fixed obstacle point, computed at one posture."""

    def __init__(self, cp: CriticalPoint) -> None:
        self.cp = cp

    @property
    def pairs(self) -> tuple[str, ...]:
        return ("link6/ball",)

    @property
    def frames(self) -> tuple[str, ...]:
        return ("iiwa_link_6",)

    def critical_points(self, snap: ModelSnapshot) -> list[CriticalPoint | None]:
        return [self.cp]


def test_held_row_carries_the_point_with_its_link_and_the_stop_rows_brake(iiwa_cfg: RobotConfig) -> None:
    model = RobotModel(iiwa_cfg, frames=("iiwa_link_6",))
    rng = np.random.default_rng(3)
    q0 = np.array([0.1, 0.5, -0.2, -1.4, 0.3, 1.1, 0.0])
    s0 = model.update(q0, np.zeros(7), 0.0)
    f0 = s0.frame("iiwa_link_6")
    local = np.array([0.03, -0.02, 0.05])
    x_r = f0.p + f0.R @ local
    x_o = x_r + np.array([0.05, 0.1, -0.02])
    d = float(np.linalg.norm(x_o - x_r))
    u = (x_o - x_r) / d
    src = _Fixed(CriticalPoint("iiwa_link_6", x_r, x_o, np.array([0.3, 0.0, 0.0]), d, 0.0))
    lim = make_limits(1, c_max=-D_S, v_max=0.4, a_min=-4.0, activation=0.3)
    con = ObstacleConstraint(7, src, lim, max_age=MAX_AGE, brake_after=BRAKE_AFTER)
    assert con.dim == 8 and con.pair_rows == 1
    rows = con.compute(s0, 1e-3)
    assert not con.conservative and np.isinf(rows.ddc_min[1:]).all() and np.isinf(rows.ddc_max[1:]).all()
    # 20 ms later the data is old: the point moves with link 6, the obstacle stays, c held >= -d_s
    q1 = q0 + 0.05 * rng.standard_normal(7)
    dq1 = 0.3 * rng.standard_normal(7)

    def point(q: np.ndarray) -> np.ndarray:
        f = model.update(q, np.zeros(7), 0.02).frame("iiwa_link_6")
        return f.p + f.R @ local

    x1 = point(q1)
    eps = 1e-6
    J_fd = np.array([(u @ point(q1 + eps * e) - u @ point(q1 - eps * e)) / (2 * eps) for e in np.eye(7)])
    s1 = model.update(q1, dq1, 0.02)
    rows = con.compute(s1, 1e-3)
    assert con.conservative and not con.stopping
    d_now = d - u @ (x1 - x_r)  # the obstacle point at rest where it was seen
    np.testing.assert_allclose(rows.c[0], max(-d_now, -D_S), atol=1e-12)
    np.testing.assert_allclose(rows.J[0], J_fd, atol=1e-7)
    np.testing.assert_allclose(rows.dc[0], J_fd @ dq1, atol=1e-7)  # no obstacle velocity in the hold
    # the row is on its limit: the approach speed bound is (about) zero
    assert rows.ddc_max[0] <= (0.0 - rows.dc[0]) / 1e-3 + 1e-6 or rows.ddc_max[0] == -4.0
    # older than max_age + brake_after: the stop rows brake every joint, the pair row is inactive
    rows = con.compute(model.update(q1, dq1, 0.2), 1e-3)
    assert con.stopping
    assert rows.ddc_min[0] == -math.inf and rows.ddc_max[0] == math.inf
    brake = np.clip(-con.stop_damping * dq1, -con.stop_deceleration, con.stop_deceleration)
    np.testing.assert_allclose(rows.ddc_min[1:], brake)
    np.testing.assert_allclose(rows.ddc_max[1:], brake)
    np.testing.assert_allclose(rows.J[1:], np.eye(7))
    # fresh data again: back to the plain row, no stop rows
    src.cp = src.cp._replace(timestamp=0.2)
    rows = con.compute(model.update(q1, dq1, 0.2), 1e-3)
    assert not con.conservative and not con.stopping and np.isinf(rows.ddc_max[1:]).all()
