"""The shared acceleration-box shaping (eq. 4.4-4.12) at its edges and in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.constraints.shaping import (
    ShapingLimits,
    ShapingWork,
    active_rows,
    make_limits,
    saturate,
    shape_box,
)
from service.errors import ConfigError, ShapeError
from service.model.snapshot import FloatArray

DT = 1e-3


def box(c: float | list[float], dc: float | list[float], lim: ShapingLimits, dt: float = DT) -> tuple[
    FloatArray, FloatArray
]:
    return shape_box(np.atleast_1d(np.asarray(c, float)), np.atleast_1d(np.asarray(dc, float)), lim, dt)


def one(**kw: float) -> ShapingLimits:
    base: dict[str, float] = {
        "c_min": -1.0, "c_max": 1.0, "v_min": -1.0, "v_max": 1.0, "a_min": -2.0, "a_max": 2.0
    }
    base.update(kw)
    return make_limits(1, **base)  # type: ignore[arg-type]


# --- edges ------------------------------------------------------------------------------------


def test_far_from_limits_at_rest_gives_acceleration_limits() -> None:
    lo, hi = box(0.0, 0.0, one(a_min=-3.0, a_max=2.0))
    assert lo[0] == -3.0 and hi[0] == 2.0


def test_at_the_upper_limit_at_rest_no_outward_acceleration() -> None:
    lo, hi = box(1.0, 0.0, one())
    assert hi[0] == pytest.approx(0.0, abs=1e-12)
    assert lo[0] == -2.0


def test_at_the_lower_limit_at_rest_no_outward_acceleration() -> None:
    lo, hi = box(-1.0, 0.0, one())
    assert lo[0] == pytest.approx(0.0, abs=1e-12)
    assert hi[0] == 2.0


def test_reaching_the_limit_with_speed_brakes_at_the_limit_of_acceleration() -> None:
    lo, hi = box(1.0 - 1e-4, 0.5, one())
    assert hi[0] == -2.0 and lo[0] == -2.0


def test_velocity_limit_term_eq_4_4() -> None:
    # far from the position limits, moving at v_max: no further acceleration
    _, hi = box(0.0, 1.0, one(c_min=-100.0, c_max=100.0))
    assert hi[0] == pytest.approx(0.0, abs=1e-9)
    _, hi = box(0.0, 1.0 - 1e-3, one(c_min=-100.0, c_max=100.0))
    assert hi[0] == pytest.approx(1.0, rel=1e-9)  # (v_max - ċ)/δt = 1 m/s²


@pytest.mark.parametrize("e", [1e-4, 1e-2, 0.5])
def test_past_the_upper_limit_returns_with_a_bounded_spring_damper(e: float) -> None:
    lim = one(recovery_rate=20.0)
    lo, hi = box(1.0 + e, 0.0, lim)
    assert lo[0] <= hi[0] <= 0.0
    assert hi[0] == pytest.approx(max(-400.0 * e, -2.0))
    assert lo[0] >= -2.0


@pytest.mark.parametrize("e", [1e-4, 1e-2, 0.5])
def test_past_the_lower_limit_is_the_mirror_image(e: float) -> None:
    lo, hi = box(-1.0 - e, 0.0, one(recovery_rate=20.0))
    assert 0.0 <= lo[0] <= hi[0] <= 2.0
    assert lo[0] == pytest.approx(min(400.0 * e, 2.0))


def test_past_the_limit_moving_outwards_brakes_with_damping() -> None:
    lo, hi = box(1.0 + 1e-3, 0.01, one(recovery_rate=20.0))
    assert hi[0] == pytest.approx(-400.0 * 1e-3 - 40.0 * 0.01)
    # returning faster than the target rate: a positive bound brakes the return
    lo, hi = box(1.0 + 1e-3, -0.5, one(recovery_rate=20.0))
    assert hi[0] == 2.0 and lo[0] <= hi[0]
    # far past: the target return rate is capped by the braking curve sqrt(a_max e)
    e = 0.5
    lo, hi = box(1.0 + e, -math.sqrt(2.0 * e), one(recovery_rate=20.0, c_max=1.0, c_min=-5.0))
    assert hi[0] == pytest.approx(-40.0 * (-math.sqrt(2.0 * e) + math.sqrt(2.0 * e)), abs=1e-9)


def test_past_the_limit_printed_rule_would_spike_but_the_box_stays_bounded() -> None:
    # eq. 3.16-3.17 fall back to v_max: the position term 2(d - ċδt)/δt² remains.
    e = 1e-3
    printed = 2.0 * (-e - 0.0) / DT**2
    assert printed < -1000.0 * 2.0
    lo, hi = box(1.0 + e, 0.0, one())
    assert -2.0 <= hi[0] <= 0.0 and lo[0] <= hi[0]


def test_asymmetric_limits_use_the_braking_of_the_right_direction() -> None:
    # Braking towards c_max needs negative acceleration (|a_min|), towards c_min positive (a_max).
    lim = one(c_min=-10.0, c_max=10.0, v_min=-math.inf, v_max=math.inf, a_min=-0.5, a_max=4.0)
    d = 1.0
    # moving up at exactly the speed from which |a_min| can stop within d: the box asks ≥ a_min
    v_up = math.sqrt(2 * 0.5 * d)
    lo, hi = box(10.0 - d, v_up, lim)
    assert hi[0] >= -0.5 - 1e-9
    # slightly faster than that: no feasible braking, the box clips at a_min
    lo, hi = box(10.0 - d, 1.01 * v_up, lim)
    assert hi[0] == -0.5
    # moving down towards c_min on the braking curve of a_max = 4: the box asks at most a_max
    v_dn = -math.sqrt(2 * 4.0 * d)
    lo, hi = box(-10.0 + d, v_dn, lim)
    assert 0.0 < lo[0] <= 4.0 + 1e-9
    lo, hi = box(-10.0 + d, 1.01 * v_dn, lim)
    assert lo[0] == 4.0


def test_no_limits_on_a_side_stays_infinite() -> None:
    lim = make_limits(2, c_min=[-1.0, -math.inf], c_max=[math.inf, 1.0], v_min=[-1.0, -math.inf],
                      a_min=[-1.0, -math.inf], a_max=[math.inf, 1.0])
    lo, hi = box([0.0, 0.0], [0.3, 0.3], lim)
    assert hi[0] == math.inf  # no position, velocity or acceleration limit above
    assert lo[1] == -math.inf
    assert math.isfinite(lo[0]) and math.isfinite(hi[1])


@pytest.mark.parametrize("c", [-3.0, 0.0, 0.4, 5.0])
def test_a_side_without_position_limit_keeps_its_velocity_and_acceleration_limits(c: float) -> None:
    # the elbow of Table 4.1: no lower position limit, v_min = -0.06 m/s, a = ±0.2 m/s²
    lim = make_limits(1, c_max=math.inf, c_min=-math.inf, v_min=-0.06, v_max=0.2, a_min=-0.2, a_max=0.2)
    for v in (-0.1, -0.06, -0.0599, 0.0, 0.1999, 0.3):
        lo, hi = box(c, v, lim)
        assert hi[0] == pytest.approx(min(max((0.2 - v) / DT, -0.2), 0.2))
        assert lo[0] == pytest.approx(max(min((-0.06 - v) / DT, 0.2), -0.2))
    # one finite side, the other only velocity-limited, at coordinates of either sign
    lim = make_limits(1, c_max=0.5, v_min=-0.06, v_max=0.2, a_min=-0.2, a_max=0.2)
    lo, hi = box(min(c, 0.4), 0.0, lim)
    assert lo[0] == -0.2 and hi[0] == 0.2


def test_activation_distance_makes_far_sides_inactive() -> None:
    lim = one(activation=0.2)
    lo, hi = box(0.0, 0.0, lim)
    assert lo[0] == -math.inf and hi[0] == math.inf
    lo, hi = box(0.85, 0.0, lim)
    assert lo[0] == -math.inf and hi[0] == 2.0
    lo, hi = box(1.1, 0.0, lim)  # past the limit: active
    assert hi[0] <= 0.0


def test_infinite_braking_reduces_to_the_position_term() -> None:
    lim = one(a_min=-math.inf, a_max=math.inf, v_min=-math.inf, v_max=math.inf)
    _, hi = box(0.9, 0.3, lim)
    assert hi[0] == pytest.approx(2 * (0.1 - 0.3 * DT) / DT**2)


def test_conflicting_sides_are_split_in_the_middle() -> None:
    # a range narrower than what the velocity allows: both sides violated at once
    lim = one(c_min=-1e-3, c_max=1e-3, v_min=-0.1, v_max=0.1, a_min=-1.0, a_max=1.0)
    lo, hi = box(1e-3 + 1e-4, -0.5, lim)
    assert lo[0] == hi[0]
    assert -1.0 <= lo[0] <= 1.0


def test_random_states_box_is_feasible_finite_and_within_acceleration_limits() -> None:
    rng = np.random.default_rng(3)
    m = 20000
    c_min = rng.uniform(-2, 0, m)
    c_max = c_min + rng.uniform(1e-3, 3, m)
    a_min = -rng.uniform(0.1, 20, m)
    a_max = rng.uniform(0.1, 20, m)
    lim = make_limits(m, c_min=c_min, c_max=c_max, v_min=-rng.uniform(0, 3, m), v_max=rng.uniform(0, 3, m),
                      a_min=a_min, a_max=a_max, recovery_rate=rng.uniform(1, 100, m),
                      braking_fraction=rng.uniform(0.1, 1.0, m), activation=rng.uniform(0, 5, m))
    c = rng.uniform(c_min - 1, c_max + 1)  # inside, and past both sides
    dc = rng.uniform(-10, 10, m)
    for dt in (1e-3, 5e-3):
        lo, hi = shape_box(c, dc, lim, dt)
        assert not (np.isnan(lo).any() or np.isnan(hi).any())
        assert (lo <= hi).all()
        act = lim.activation
        np.testing.assert_array_equal(np.isinf(hi), c_max - c > act)  # inactive exactly when far
        np.testing.assert_array_equal(np.isinf(lo), c - c_min > act)
        fl, fh = np.isfinite(lo), np.isfinite(hi)
        assert (lo[fl] >= a_min[fl]).all() and (lo[fl] <= a_max[fl]).all()
        assert (hi[fh] >= a_min[fh]).all() and (hi[fh] <= a_max[fh]).all()
        assert fl.mean() > 0.3 and fh.mean() > 0.3


def test_buffers_are_reused_and_inputs_untouched() -> None:
    lim = one()
    w = ShapingWork(1)
    lo, hi = np.zeros(1), np.zeros(1)
    c, dc = np.array([0.5]), np.array([0.2])
    r_lo, r_hi = shape_box(c, dc, lim, DT, out_lo=lo, out_hi=hi, work=w)
    assert r_lo is lo and r_hi is hi
    assert c[0] == 0.5 and dc[0] == 0.2


def test_shape_errors_and_bad_limits() -> None:
    with pytest.raises(ShapeError):
        shape_box(np.zeros(2), np.zeros(1), one(), DT)
    with pytest.raises(ValueError, match="dt"):
        shape_box(np.zeros(1), np.zeros(1), one(), 0.0)
    with pytest.raises(ConfigError, match="c_min < c_max"):
        one(c_min=1.0, c_max=1.0)
    with pytest.raises(ConfigError, match="a_min < 0"):
        one(a_min=0.5)
    with pytest.raises(ConfigError, match="recovery_rate"):
        one(recovery_rate=math.inf)
    with pytest.raises(ShapeError):
        make_limits(2, c_min=[0.0, 1.0, 2.0])


def test_active_rows_and_saturate() -> None:
    lo = np.array([-1.0, -1.0, -math.inf, 0.0])
    hi = np.array([1.0, 1.0, math.inf, 0.0])
    ddc = np.array([2.0, -1.0, 5.0, 0.0])
    side = active_rows(ddc, lo, hi)
    assert side.tolist() == [1, -1, 0, 1]
    sat, n = saturate(ddc, lo, hi)
    assert sat.tolist() == [1.0, -1.0, 5.0, 0.0] and n == 1


# --- closed loop: a 1-D double integrator driven by the box ----------------------------------


def _simulate(
    c: FloatArray, v: FloatArray, lim: ShapingLimits, dt: float, steps: int, rng: np.random.Generator,
    push: float | None = None,
) -> dict[str, FloatArray]:
    """Exact zero-order-hold integration of c̈ = clip(aggressive desired, box); rows = trajectories."""
    m = len(c)
    w = ShapingWork(m)
    lo, hi, a = np.zeros(m), np.zeros(m), np.zeros(m)
    sign = np.where(rng.random(m) < 0.5, -1.0, 1.0) if push is None else np.full(m, push)
    hist = {"c": np.zeros((steps, m)), "v": np.zeros((steps, m)), "a": np.zeros((steps, m))}
    for k in range(steps):
        shape_box(c, v, lim, dt, out_lo=lo, out_hi=hi, work=w)
        if push is None:
            flip = rng.random(m) < 0.004
            sign[flip] *= -1.0
        np.clip(sign * 1e4, lo, hi, out=a)
        c = c + v * dt + 0.5 * a * dt * dt
        v = v + a * dt
        hist["c"][k], hist["v"][k], hist["a"][k] = c, v, a
    return hist


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
def test_simulation_from_viable_states_never_leaves_the_limits(dt: float) -> None:
    rng = np.random.default_rng(7)
    m = 400
    c_min = rng.uniform(-0.3, -0.02, m)
    c_max = rng.uniform(0.02, 0.3, m)
    a_min = -rng.uniform(0.2, 10.0, m)
    a_max = rng.uniform(0.2, 10.0, m)
    v_max = rng.uniform(0.05, 3.0, m)
    v_min = -rng.uniform(0.05, 3.0, m)
    kappa = np.where(rng.random(m) < 0.5, 1.0, rng.uniform(0.5, 1.0, m))  # braking fractions
    lim = make_limits(m, c_min=c_min, c_max=c_max, v_min=v_min, v_max=v_max, a_min=a_min, a_max=a_max,
                      braking_fraction=kappa)
    c = rng.uniform(c_min, c_max)
    v_hi = np.minimum(v_max, np.sqrt(2 * -a_min * (c_max - c)))
    v_lo = np.maximum(v_min, -np.sqrt(2 * a_max * (c - c_min)))
    v = rng.uniform(v_lo, v_hi)
    h = _simulate(c, v, lim, dt, 1500, rng)
    over = max((h["c"] - c_max).max(), (c_min - h["c"]).max())
    v_over = max((h["v"] - v_max).max(), (v_min - h["v"]).max())
    print(f"\ndt={dt}: max position overshoot {over:.3e}, max velocity excess {v_over:.3e}")
    assert over <= 1e-12
    assert v_over <= 1e-12
    assert ((h["a"] >= a_min - 1e-12) & (h["a"] <= a_max + 1e-12)).all()
    # the limits are actually reached (the test is not vacuous)
    reached = ((h["c"].max(axis=0) > c_max - 1e-4) | (h["c"].min(axis=0) < c_min + 1e-4)).mean()
    print(f"fraction of trajectories that reached a limit within 0.1 mm: {reached:.2f}")
    assert reached > 0.5


def _printed_upper(
    c: float, v: float, c_max: float, v_max: float, brake: float, a_min: float, a_max: float, dt: float
) -> float:
    """Eq. 4.8/4.12 as printed (root at the current position), clipped into [a_min, a_max]."""
    d = c_max - c
    vs = min(v_max, math.sqrt(2 * brake * max(d, 0.0)))
    hi = min(2 * (d - v * dt) / dt**2, (vs - v) / dt, a_max)
    return max(hi, a_min)


def _overshoot_printed(brake_of_upper: float, a_min: float, a_max: float, dt: float) -> float:
    c, v, worst = -0.5, 0.0, 0.0
    for _ in range(3000):
        a = _printed_upper(c, v, 0.0, 3.0, brake_of_upper, a_min, a_max, dt)
        c, v = c + v * dt + 0.5 * a * dt * dt, v + a * dt
        worst = max(worst, c)
    return worst


def test_printed_forms_overshoot_where_the_shaping_does_not() -> None:
    # 1) braking with a_max towards the upper limit while |a_min| < a_max overshoots badly;
    #    the braking deceleration towards c_max must be |a_min|.
    wrong = _overshoot_printed(brake_of_upper=5.0, a_min=-0.5, a_max=5.0, dt=1e-3)
    #    Mirrored: braking with |a_min| towards the lower limit while a_max < |a_min| (the
    #    DESIGN.md reading of eq. 4.9) is the same situation (mirrored range [-a_max, -a_min]).
    wrong_lower = _overshoot_printed(brake_of_upper=4.0, a_min=-0.5, a_max=4.0, dt=1e-3)
    # 2) the printed root at the current position overshoots in discrete time (δt = 5 ms).
    lagged = _overshoot_printed(brake_of_upper=0.5, a_min=-0.5, a_max=5.0, dt=5e-3)
    rng = np.random.default_rng(0)
    lim = make_limits(1, c_min=-10.0, c_max=0.0, v_min=-3.0, v_max=3.0, a_min=-0.5, a_max=5.0)
    ours = max(
        _simulate(np.array([-0.5]), np.array([0.0]), lim, dt, 3000, rng, push=1.0)["c"].max()
        for dt in (1e-3, 5e-3)
    )
    print(f"\novershoot: a_max as upper braking {wrong:.3e} m, |a_min| as lower braking "
          f"{wrong_lower:.3e} m, printed root {lagged:.3e} m, shaping {ours:.3e} m")
    assert wrong > 0.1 and wrong_lower > 0.1
    assert lagged > 1e-4
    assert ours <= 1e-12


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["upper", "lower"])
def test_pushed_past_the_limit_returns_smoothly(side: float) -> None:
    rng = np.random.default_rng(1)
    omega, A, dt = 20.0, 5.0, 1e-3
    lim = make_limits(3, c_min=-1.0, c_max=1.0, v_min=-2.0, v_max=2.0, a_min=-A, a_max=A, recovery_rate=omega)
    # released at rest past the limit; still moving outwards; far past (acceleration-saturated)
    c0 = side * np.array([1.005, 1.002, 1.3])
    v0 = side * np.array([0.0, 0.05, 0.0])
    h = _simulate(c0, v0, lim, dt, 2000, rng, push=side)  # the task keeps pushing outwards
    a, c = side * h["a"], side * h["c"]  # mirrored to the upper side
    # jerk while past the limit (the return law); re-entering, the inside box takes over
    past = (c[:-1] > 1.0) & (c[1:] > 1.0)
    jerk = np.where(past, np.abs(np.diff(a, axis=0)), 0.0).max(axis=0) / dt
    jerk_bound = omega**2 * np.abs(h["v"]).max(axis=0) + 2 * omega * A
    print(f"\nreturn ({side:+.0f}): max |c̈| {np.abs(a).max():.3f} (limit {A}), "
          f"max jerk {jerk.max():.1f} m/s³ (bound {jerk_bound.max():.1f}); "
          f"final offset {np.abs(c[-1] - 1.0).max():.2e}")
    assert np.abs(a).max() <= A + 1e-12
    assert (jerk <= jerk_bound * 1.05).all()
    # back at the limit, and resting there despite the outward push
    assert (np.abs(c[-1] - 1.0) < 1e-6).all()
    assert (np.abs(h["v"][-1]) < 1e-4).all()
    # released at rest: the return is monotone (critically damped, no oscillation), and none of
    # the three overshoots into the admissible range by more than a fraction of its excursion
    first = c[:, 0]
    assert (np.diff(first) <= 1e-12).all()
    assert first.min() >= 1.0 - 1e-9
    inward = 1.0 - c.min(axis=0)
    assert (inward <= 0.05 * (side * c0 - 1.0)).all()


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
def test_matches_the_reference_implementation(dt: float) -> None:
    """The per-cycle form agrees with the step-by-step first implementation on random rows,
    with missing position limits, infinite velocity/acceleration limits and activation."""
    from shaping_reference import reference_shape_box

    rng = np.random.default_rng(11)
    m = 6000
    c_min = rng.uniform(-2, 0, m)
    c_max = c_min + rng.uniform(1e-3, 3, m)
    c_min[rng.random(m) < 0.15] = -math.inf
    c_max[rng.random(m) < 0.15] = math.inf
    both = ~np.isfinite(c_min) & ~np.isfinite(c_max)
    c_min[both] = -1.0  # make_limits needs a finite pair or one side
    v_max = np.where(rng.random(m) < 0.1, math.inf, rng.uniform(0, 3, m))
    a_max = np.where(rng.random(m) < 0.1, math.inf, rng.uniform(0.1, 20, m))
    a_min = np.where(rng.random(m) < 0.1, -math.inf, -rng.uniform(0.1, 20, m))
    act = np.where(rng.random(m) < 0.5, math.inf, rng.uniform(0, 5, m))
    lim = make_limits(m, c_min=c_min, c_max=c_max, v_min=-rng.uniform(0, 3, m), v_max=v_max,
                      a_min=a_min, a_max=a_max, recovery_rate=rng.uniform(1, 100, m),
                      braking_fraction=rng.uniform(0.1, 1.0, m), activation=act)
    lo_c = np.where(np.isfinite(c_min), c_min, -3.0)
    hi_c = np.where(np.isfinite(c_max), c_max, 3.0)
    c = rng.uniform(lo_c - 1, hi_c + 1)
    dc = rng.uniform(-10, 10, m)
    lo, hi = shape_box(c, dc, lim, dt)
    # The reference applies "no position limit -> inactive" to every such side as soon as any
    # row has a finite activation; the documented rule (and the new form) is per row.
    per_row = np.isfinite(lim.activation)
    for sel in (per_row, ~per_row):
        sub = make_limits(int(sel.sum()), **{k: getattr(lim, k)[sel] for k in lim._fields})
        r_lo, r_hi = reference_shape_box(c[sel], dc[sel], sub, dt)
        for new, ref in ((lo[sel], r_lo), (hi[sel], r_hi)):
            np.testing.assert_array_equal(np.isinf(new), np.isinf(ref))
            fin = np.isfinite(ref)
            np.testing.assert_allclose(new[fin], ref[fin], rtol=1e-9, atol=1e-9)
