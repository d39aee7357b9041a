"""The shared acceleration-box shaping of unilateral constraints (thesis eq. 3.11-3.19, 4.4-4.12).

Every constraint row is a coordinate ``c`` with limits

    c_min ≤ c ≤ c_max,   v_min ≤ ċ ≤ v_max,   a_min ≤ c̈ ≤ a_max,

and the control holds ``c̈`` constant over one control period ``δt`` (zero-order hold), so that
``ċ⁺ = ċ + c̈ δt`` and ``c⁺ = c + ċ δt + ½ c̈ δt²`` (eq. 4.2). `shape_box` turns the current
``(c, ċ)`` of every row into the admissible box ``[c̈_min, c̈_max]`` (eq. 4.10). The derivation is
given for the upper side; the lower side is its mirror image (``c → -c``, ``c_max → -c_min``,
``v_max → -v_min``, ``a_min ↔ -a_max``).

**Inside the limit** (``d = c_max - c ≥ 0``), the upper bound is the minimum of

1. the position term of eq. 4.5: ``2 (d - ċ δt) / δt²`` (``c⁺ ≤ c_max``);
2. the velocity term of eq. 4.4: ``(v_max - ċ) / δt`` (``ċ⁺ ≤ v_max``);
3. the shaped-velocity term that replaces ``√(2 a d)`` of eq. 4.8, written for discrete time
   (the thesis cites [Del18] for this). The set ``ċ ≤ √(2 b d)`` (``b`` the braking deceleration)
   is the set from which the coordinate can still stop before ``c_max``. Requiring the *next*
   state to lie in it, ``ċ⁺² ≤ 2 b (d - ċ δt - ½ c̈ δt²)`` with ``ċ⁺ = ċ + c̈ δt``, gives
   ``ċ⁺² + b δt ċ⁺ - b (2d - ċ δt) ≤ 0``, hence, with ``s = 2d - ċ δt ≥ 0``,

       ċ⁺ ≤ y* = s / (δt/2 + √(δt²/4 + s/b)),    c̈ ≤ (y* - ċ) / δt.

   (``s < 0`` means ``ċ δt > 2d``; then every ``ċ⁺`` that term 1 allows is negative, and
   term 1 alone is exact.) From any state with ``ċ ≤ √(2 b d)`` the deceleration ``c̈ = -b``
   satisfies this bound (expand both sides: it reduces to ``ċ² ≤ 2 b d``), so the set is
   invariant: starting inside it the box never asks for more than ``b`` and the limit is never
   crossed. The printed form, ``(min(v_max, √(2 b d)) - ċ) / δt``, evaluates the root at the
   current instead of the next position; in discrete time it lets the coordinate overshoot
   (3.4 mm at δt = 5 ms in ``test_printed_forms_overshoot_where_the_shaping_does_not``) and
   then asks for more than ``b``. The rationalised form above has no cancellation and tends to
   term 1 for ``b → ∞``.
4. ``a_max``.

**Which deceleration brakes which side.** Stopping before the *upper* limit needs a negative
acceleration, so ``b = κ |a_min|`` there, and stopping before the *lower* limit needs a positive
one, ``b = κ a_max``. Eq. 4.8 prints ``a_max`` for the upper side; eq. 4.9 prints ``a_max`` for
the lower side, which is right (a note in DESIGN.md asks for ``|a_min|`` there; that would be the
deceleration of the wrong direction and lets the coordinate overshoot when ``|a_min| > a_max``,
see the tests). For symmetric limits all forms agree. The braking fraction ``κ ∈ (0, 1]``
(default 1, as in the thesis) plans the braking with part of the deceleration so that the rest
can absorb tracking errors: with ``κ = 1`` a coordinate braking on the curve has no margin left,
and a nonlinear ``c(q)`` (the realised ``c̈`` differs from the commanded one by ~0.05 % within a
period) crossed a wall by 0.09 mm in ``test_constraint_closed_loop.py`` (1e-10 m with 0.9).

**Past the limit** (``e = c - c_max > 0``, e.g. a human pushed the coordinate through it, or a
tracking error). Eq. 3.16-3.17 fall back to ``v_max``, which leaves term 1,
``2 (d - ċ δt) / δt²``: a dead-beat return in one period, i.e. an acceleration of order
``e / δt²`` (2000 m/s² for 1 mm at 1 ms), and a box that can be empty. Here the upper bound
becomes a return that tracks a target return rate ``r(e)`` with gain ``2ω``,

    c̈_max = min(-2ω (ċ + r(e)), (v_max - ċ) / δt),   r(e) = min(ω e / 2, √(a_max e)),

with the recovery rate ``ω`` [1/s] of the row. For small ``e`` this is
``c̈_max = -ω² e - 2ω ċ``: a critically damped unit-mass spring-damper with time constant
``1/ω``, so a coordinate released past its limit (the task still pushing outwards, ``c̈ = c̈_max``)
returns monotonically and without a step in the commanded acceleration, and a coordinate still
moving outwards is braked by ``2ω ċ``. For large ``e`` the return rate is capped by the braking
curve ``√(2 β e)`` with ``β = a_max / 2`` (half the deceleration that can stop the return, the
other half left to the tracking), so the coordinate arrives at the limit slowly instead of
overshooting into the admissible range. The law is continuous and Lipschitz in ``(c, ċ)``
(``r`` is Lipschitz: the linear branch is the smaller one near 0), equals the inside value 0 at
``(e, ċ) = (0, 0)`` (a coordinate resting on its limit sees one law), and its jerk is bounded by
``2ω |c̈| + ω² |ċ|``. A positive ``c̈_max`` past the limit only occurs while the coordinate is
already returning faster than ``r(e)`` (it brakes the return, it never pushes outwards).

**Bounds and feasibility.** Each active side is then clipped into ``[a_min, a_max]`` (so neither
bound ever asks for more than the acceleration limits, eq. 4.11-4.12), which also clips the inside
terms of a state that can no longer stop in time (it brakes with ``b`` and crosses the limit by at
most what the physics allows; the return law takes over). If the two sides still conflict
(``c̈_min > c̈_max``, possible only when both sides are violated at once, e.g. a range narrower
than the braking distance), both are set to their midpoint, so the box is never empty.

**Inactive sides.** A side whose position, velocity and acceleration limits are all infinite stays
at ``±inf``. A side whose distance to its position limit exceeds the row's ``activation``
distance is also inactive (``±inf``); ``activation = inf`` (the default) keeps every side active,
as in the thesis. An infinite position limit with a finite activation makes that side inactive.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, model_validator

from service.config.base import Angle, StrictModel
from service.errors import ConfigError, ShapeError, check_shape
from service.model.snapshot import FloatArray

DEFAULT_RECOVERY_RATE = 20.0
"""Default recovery rate ``ω`` [1/s] of the return law past a limit (time constant 50 ms)."""

_ACTIVE_TOL = 1e-9


class ShapingLimits(NamedTuple):
    """Limits of ``m`` constraint rows (arrays of shape (m,), read by `shape_box`).

    Attributes:
        c_min: Lower position limits [m or rad] (``-inf``: none).
        c_max: Upper position limits [m or rad] (``+inf``: none).
        v_min: Lower velocity limits [m/s or rad/s], ``≤ 0`` (``-inf``: none).
        v_max: Upper velocity limits, ``≥ 0`` (``+inf``: none).
        a_min: Lower acceleration limits [m/s² or rad/s²], ``< 0``; ``|a_min|`` is also the
            braking deceleration towards ``c_max`` (``-inf``: unlimited).
        a_max: Upper acceleration limits, ``> 0``; also the braking deceleration towards
            ``c_min`` (``+inf``: unlimited).
        recovery_rate: ``ω`` [1/s] of the return law past a limit, ``> 0`` and finite.
        activation: Distance to a position limit [m or rad] beyond which that side is inactive
            (``+inf``: always active), ``≥ 0``.
        braking_fraction: ``κ ∈ (0, 1]``: the velocity shaping plans to brake with ``κ`` times
            the available deceleration, keeping ``(1 - κ)`` of it to correct tracking errors
            (1: the thesis).
    """

    c_min: FloatArray
    c_max: FloatArray
    v_min: FloatArray
    v_max: FloatArray
    a_min: FloatArray
    a_max: FloatArray
    recovery_rate: FloatArray
    activation: FloatArray
    braking_fraction: FloatArray

    @property
    def dim(self) -> int:
        """Number of rows m."""
        return int(self.c_min.shape[0])


Scalar = float | Sequence[float] | FloatArray


def _row(name: str, value: Scalar, m: int) -> FloatArray:
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        return np.full(m, float(arr))
    if arr.shape != (m,):
        raise ShapeError(f"{name}: expected a scalar or shape ({m},), got {arr.shape}")
    return arr.copy()


def make_limits(
    m: int,
    *,
    c_min: Scalar = -math.inf,
    c_max: Scalar = math.inf,
    v_min: Scalar = -math.inf,
    v_max: Scalar = math.inf,
    a_min: Scalar = -math.inf,
    a_max: Scalar = math.inf,
    recovery_rate: Scalar = DEFAULT_RECOVERY_RATE,
    activation: Scalar = math.inf,
    braking_fraction: Scalar = 1.0,
    where: str = "",
) -> ShapingLimits:
    """Build and validate `ShapingLimits` for ``m`` rows (scalars are broadcast).

    Args:
        m: Number of rows.
        c_min: Lower position limits [m or rad].
        c_max: Upper position limits.
        v_min: Lower velocity limits, ``≤ 0``.
        v_max: Upper velocity limits, ``≥ 0``.
        a_min: Lower acceleration limits, ``< 0``.
        a_max: Upper acceleration limits, ``> 0``.
        recovery_rate: ``ω`` [1/s], finite and ``> 0``.
        activation: Activation distances, ``≥ 0`` (``inf``: always active).
        braking_fraction: ``κ ∈ (0, 1]`` of the velocity shaping.
        where: Prefix of error messages (e.g. the constraint name).

    Returns:
        The limits (new arrays).

    Raises:
        ShapeError: If an array does not have ``m`` values.
        ConfigError: If a limit is NaN or out of its range, or ``c_min ≥ c_max``.
    """
    lim = ShapingLimits(
        _row("c_min", c_min, m), _row("c_max", c_max, m), _row("v_min", v_min, m),
        _row("v_max", v_max, m), _row("a_min", a_min, m), _row("a_max", a_max, m),
        _row("recovery_rate", recovery_rate, m), _row("activation", activation, m),
        _row("braking_fraction", braking_fraction, m),
    )
    for key, arr in zip(lim._fields, lim, strict=True):
        if np.isnan(arr).any():
            raise ConfigError(f"{where}{key}: NaN in {arr.tolist()}")
    checks = (
        ("c_min < c_max", lim.c_min < lim.c_max),
        ("v_min <= 0", lim.v_min <= 0.0),
        ("v_max >= 0", lim.v_max >= 0.0),
        ("a_min < 0", lim.a_min < 0.0),
        ("a_max > 0", lim.a_max > 0.0),
        ("0 < recovery_rate < inf", (lim.recovery_rate > 0.0) & np.isfinite(lim.recovery_rate)),
        ("activation >= 0", lim.activation >= 0.0),
        ("0 < braking_fraction <= 1", (lim.braking_fraction > 0.0) & (lim.braking_fraction <= 1.0)),
        ("c_min < inf", lim.c_min < math.inf),
        ("c_max > -inf", lim.c_max > -math.inf),
    )
    for text, ok in checks:
        if not ok.all():
            bad = np.flatnonzero(~ok).tolist()
            raise ConfigError(f"{where}limits: expected {text} for every row; violated in rows {bad}")
    return lim


def _ufunc_clip() -> Callable[..., FloatArray]:
    """The ``clip`` ufunc of numpy (``np.clip`` adds microseconds of Python around it), or a fallback."""
    clip = getattr(getattr(getattr(np, "_core", None), "umath", None), "clip", None)
    if isinstance(clip, np.ufunc):
        x = np.array([-3.0, 0.5, 3.0, np.nan])
        got = clip(x, np.full(4, -1.0), np.full(4, 2.0), out=np.zeros(4))
        if np.array_equal(got, [-1.0, 0.5, 2.0, np.nan], equal_nan=True):
            return clip

    def fallback(x: FloatArray, lo: FloatArray, hi: FloatArray, out: FloatArray) -> FloatArray:
        np.maximum(x, lo, out=out)
        return np.minimum(out, hi, out=out)

    return fallback


_clip = _ufunc_clip()
"""``_clip(x, lo, hi, out=out)``: ``min(max(x, lo), hi)`` elementwise, NaN kept (one ufunc call)."""

_NO_LIMIT = 1e200
"""Finite stand-in of a missing position limit: every position term of that side is then larger
than any velocity or acceleration bound (and the side is never past it)."""


class ShapingWork:
    """Scratch and I/O buffers of the box shaping for ``m`` rows (one per constraint or stack).

    Both sides are processed in one pass over ``(2, m)`` stacked entries: row 0 the upper side,
    row 1 the mirrored lower side (``c → -c``). The caller writes ``c`` into ``cc[0]`` and ``ċ``
    into ``vv[0]`` and calls `ShapingWork.shape`; ``c̈_max`` is then in ``box[0]`` and ``c̈_min``
    in ``box[1]`` (constraints keep views of these rows as their own buffers, so nothing is
    copied). The per-side constants derived from a `ShapingLimits` are cached and recomputed only
    when another limits object (or control period) is passed.

    Per cycle the shaping is 17 numpy calls for any number of rows (inside the limits; a few more
    for rows past a limit, with finite activation distances, or in conflict): the terms of the
    module docstring are evaluated in the velocity form ``c̈ = (w - ċ)/δt`` with
    ``w = min(2d/δt - ċ, y*, v_lim)``, ``y* = ẽ / (½ + √(¼ + ẽ/(b δt)))``, ``ẽ = max(2d/δt - ċ, 0)``
    (the same bounds as the module's terms 1-3; for ``2d/δt < ċ``, ``y* = 0`` and the minimum is
    term 1, as the module's "``s < 0``" case).
    """

    def __init__(self, m: int) -> None:
        self.m = m
        shape = (2, m)
        self.cc, self.vv, self.box = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        self.d, self.u, self.e, self.y = (np.zeros(shape) for _ in range(4))
        self._d_flat = self.d.reshape(-1)
        self.mask = np.zeros(shape, dtype=bool)
        self.conflict = np.zeros(m, dtype=bool)
        self.mid = np.zeros(m)
        self._limits: ShapingLimits | None = None
        self._dt = math.nan
        # Per-side constants (stacked): limit as an upper bound (_NO_LIMIT where none), velocity
        # limit towards it, 1/braking (and over δt), acceleration range, return-law gains,
        # activation distances, sides that are never limited.
        self.limit, self.vlim, self.inv_brake, self.ib_dt, self.top, self.bottom, self.top_fin = (
            np.zeros(shape) for _ in range(7)
        )
        self.half_omega, self.minus_two_omega, self.act = (np.zeros(shape) for _ in range(3))
        self.free = np.zeros(shape, dtype=bool)
        self.any_free = False
        self.any_activation = False
        # Unmirrored output (row 1 is c̈_min): the acceleration range and the inactive values.
        self.sign = np.array([[1.0], [-1.0]])
        self.sign_dt = np.zeros((2, 1))
        self.signed_inf = np.array([[math.inf], [-math.inf]])
        self.clip_lo, self.clip_hi = np.zeros(shape), np.zeros(shape)
        self.hi_row, self.lo_row = self.box[0], self.box[1]
        self._no_conflict = np.zeros(m, dtype=bool).tobytes()

    def prepare(self, lim: ShapingLimits, dt: float | None = None) -> None:
        """Cache the stacked per-side constants of ``lim`` (no-op for the cached object and δt)."""
        if lim is not self._limits:
            m = self.m
            if lim.dim != m:
                raise ShapeError(f"work: expected limits for {m} rows, got {lim.dim}")
            self.limit[0], self.limit[1] = lim.c_max, -lim.c_min
            no_limit = ~np.isfinite(self.limit)
            self.limit[no_limit] = _NO_LIMIT
            self.vlim[0], self.vlim[1] = lim.v_max, -lim.v_min
            self.inv_brake[0] = 1.0 / (lim.braking_fraction * -lim.a_min)  # inf -> 0: term 1 alone
            self.inv_brake[1] = 1.0 / (lim.braking_fraction * lim.a_max)
            self.top[0], self.top[1] = lim.a_max, -lim.a_min
            self.bottom[0], self.bottom[1] = lim.a_min, -lim.a_max
            np.minimum(self.top, 1e200, out=self.top_fin)
            self.clip_lo[0], self.clip_lo[1] = lim.a_min, lim.a_min
            self.clip_hi[0], self.clip_hi[1] = lim.a_max, lim.a_max
            self.half_omega[:] = 0.5 * lim.recovery_rate
            self.minus_two_omega[:] = -2.0 * lim.recovery_rate
            self.act[:] = lim.activation
            self.any_activation = bool(np.isfinite(self.act).any())
            self.free[:] = no_limit & np.isinf(self.vlim) & np.isinf(self.top)
            self.any_free = bool(self.free.any())
            self._limits = lim
            self._dt = math.nan
        if dt is not None and dt != self._dt:
            if not (dt > 0.0 and math.isfinite(dt)):
                raise ValueError(f"dt: expected a positive finite control period [s], got {dt}")
            np.multiply(self.inv_brake, 1.0 / dt, out=self.ib_dt)
            np.multiply(self.sign, 1.0 / dt, out=self.sign_dt)
            self._dt = dt

    def shape(self, dt: float) -> None:
        """Shape the box of ``(cc[0], vv[0])`` into ``box`` (``c̈_max`` row 0, ``c̈_min`` row 1).

        Needs `prepare` to have been called with the limits (and is not checked here: this is
        the per-cycle path). See `shape_box` for the law.
        """
        if dt != self._dt:
            if self._limits is None:
                raise ShapeError("work: prepare() was not called")
            self.prepare(self._limits, dt)
        cc, vv, d, u, e, y, out = self.cc, self.vv, self.d, self.u, self.e, self.y, self.box
        # Mirror the lower side; distance to the limit.
        np.negative(cc[0], out=cc[1])
        np.negative(vv[0], out=vv[1])
        np.subtract(self.limit, cc, out=d)
        # u = 2d/δt - v (term 1 is (u - v)/δt); the shaped term y* (term 3); term 2 is v_lim.
        np.multiply(d, 2.0 / dt, out=u)
        u -= vv
        # min(u, y*) = u / (½ + √(¼ + ẽ/(b δt))): for u ≥ 0 that is y* (≤ u, the denominator is
        # ≥ 1), for u < 0 (ẽ = 0) the denominator is exactly 1 and the quotient u.
        np.maximum(u, 0.0, out=e)
        np.multiply(e, self.ib_dt, out=y)
        y += 0.25
        np.sqrt(y, out=y)
        y += 0.5
        np.divide(u, y, out=out)
        np.minimum(out, self.vlim, out=out)
        out -= vv
        # Over δt, and the lower side mirrored back (row 1 becomes c̈_min) in the same call.
        np.multiply(out, self.sign_dt, out=out)
        if self._d_flat[d.argmin()] < 0.0:
            self._past(dt)
        # Acceleration range (eq. 4.11-4.12, unmirrored), activation, sides without any limit.
        _clip(out, self.clip_lo, self.clip_hi, out=out)
        if self.any_activation:
            np.greater(d, self.act, out=self.mask)
            np.copyto(out, self.signed_inf, where=self.mask)
        if self.any_free:
            np.copyto(out, self.signed_inf, where=self.free)
        # Feasibility: a conflict (both sides violated at once) is split in the middle.
        hi, lo = self.hi_row, self.lo_row
        np.less(hi, lo, out=self.conflict)
        if self.conflict.tobytes() != self._no_conflict:
            mid = self.mid
            np.add(lo, hi, out=mid, where=self.conflict)  # conflicting rows have finite bounds
            np.multiply(mid, 0.5, out=mid, where=self.conflict)
            np.copyto(lo, mid, where=self.conflict)
            np.copyto(hi, mid, where=self.conflict)

    def _past(self, dt: float) -> None:
        """Sides past their limit: min(-2ω (v + r(e)), (v_lim - v)/δt), r = min(ωe/2, √(a_top e))."""
        d, e, y, mask, vv, out = self.d, self.e, self.y, self.mask, self.vv, self.box
        np.less(d, 0.0, out=mask)
        np.negative(d, out=e)
        np.maximum(e, 0.0, out=e)
        np.multiply(self.top_fin, e, out=y)
        np.sqrt(y, out=y)
        np.multiply(self.half_omega, e, out=e)
        np.minimum(e, y, out=e)
        e += vv
        e *= self.minus_two_omega
        np.subtract(self.vlim, vv, out=y)
        y *= 1.0 / dt
        np.minimum(e, y, out=e)
        e *= self.sign  # unmirror the lower side, as `shape` did for the inside terms
        np.copyto(out, e, where=mask)


def shape_box(
    c: FloatArray,
    dc: FloatArray,
    limits: ShapingLimits,
    dt: float,
    *,
    out_lo: FloatArray | None = None,
    out_hi: FloatArray | None = None,
    work: ShapingWork | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Admissible acceleration box ``[c̈_min, c̈_max]`` of every row (eq. 4.4-4.12, see module).

    Args:
        c: Coordinates ``c ∈ R^m`` [m or rad].
        dc: Rates ``ċ ∈ R^m``.
        limits: Row limits (`make_limits`).
        dt: Control period ``δt`` [s], ``> 0``.
        out_lo: Buffer for ``c̈_min`` (shape (m,)); allocated if omitted.
        out_hi: Buffer for ``c̈_max`` (shape (m,)); allocated if omitted.
        work: Scratch buffers for m rows; allocated if omitted (pass one in the control loop,
            or use `ShapingWork.shape` on its buffers directly).

    Returns:
        ``(c̈_min, c̈_max)``: the output buffers. Always ``c̈_min ≤ c̈_max``; finite bounds lie in
        ``[a_min, a_max]``; inactive sides are ``∓inf``.

    Raises:
        ShapeError: If an array does not have the rows of ``limits``.
        ValueError: If ``dt`` is not positive and finite.
    """
    m = limits.dim
    check_shape("c", c, (m,))
    check_shape("dc", dc, (m,))
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt: expected a positive finite control period [s], got {dt}")
    lo = np.empty(m) if out_lo is None else out_lo
    hi = np.empty(m) if out_hi is None else out_hi
    check_shape("out_lo", lo, (m,))
    check_shape("out_hi", hi, (m,))
    w = ShapingWork(m) if work is None else work
    if w.m != m:
        raise ShapeError(f"work: expected buffers for {m} rows, got {w.m}")
    w.prepare(limits, dt)
    w.cc[0] = c
    w.vv[0] = dc
    w.shape(dt)
    hi[:] = w.box[0]
    lo[:] = w.box[1]
    return lo, hi


def active_rows(
    ddc: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    *,
    tol: float = _ACTIVE_TOL,
    out: NDArray[np.int8] | None = None,
) -> NDArray[np.int8]:
    """Which rows an acceleration saturates: ``+1`` at/above ``c̈_max``, ``-1`` at/below ``c̈_min``.

    A row is active on a side when ``c̈`` reaches the bound within ``tol (1 + |bound|)``; infinite
    bounds are never active. A row with ``c̈_min = c̈_max`` reports ``+1``.

    Args:
        ddc: Constraint accelerations ``c̈ = J_c q̈ + J̇_c q̇ ∈ R^m``.
        lo: ``c̈_min ∈ R^m``.
        hi: ``c̈_max ∈ R^m``.
        tol: Relative tolerance.
        out: int8 buffer of shape (m,); allocated if omitted.

    Returns:
        ``out`` with values in {-1, 0, +1}.
    """
    m = lo.shape[0]
    check_shape("ddc", ddc, (m,))
    check_shape("hi", hi, (m,))
    res = np.zeros(m, dtype=np.int8) if out is None else out
    check_shape("out", res, (m,))
    res[:] = 0
    with np.errstate(invalid="ignore"):
        at_lo = np.isfinite(lo) & (ddc <= lo + tol * (1.0 + np.abs(lo)))
        at_hi = np.isfinite(hi) & (ddc >= hi - tol * (1.0 + np.abs(hi)))
    res[at_lo] = -1
    res[at_hi] = 1
    return res


def saturate(
    ddc: FloatArray, lo: FloatArray, hi: FloatArray, *, out: FloatArray | None = None
) -> tuple[FloatArray, int]:
    """Clip accelerations into the box (``c̈_sat`` of eq. 3.19) and count the rows outside.

    Args:
        ddc: Constraint accelerations ``c̈ ∈ R^m``.
        lo: ``c̈_min ∈ R^m``.
        hi: ``c̈_max ∈ R^m``.
        out: Buffer of shape (m,) (may be ``ddc`` itself); allocated if omitted.

    Returns:
        ``(c̈_sat, n)``: the clipped accelerations and the number of rows that were strictly
        outside ``[c̈_min, c̈_max]``.
    """
    m = lo.shape[0]
    check_shape("ddc", ddc, (m,))
    check_shape("hi", hi, (m,))
    res = np.empty(m) if out is None else out
    check_shape("out", res, (m,))
    n = int(np.count_nonzero(ddc > hi) + np.count_nonzero(ddc < lo))
    np.clip(ddc, lo, hi, out=res)
    return res, n


class LinearMotionLimitsConfig(StrictModel):
    """Velocity, acceleration and recovery keys of a translational row [m/s, m/s²].

    Attributes:
        velocity_max: Upper velocity limit ``v_max ≥ 0`` [m/s]; ``.inf``: none.
        velocity_min: Lower velocity limit ``v_min ≤ 0`` [m/s]; default ``-velocity_max``.
        acceleration_max: ``a_max > 0`` [m/s²]; also the braking deceleration towards the
            lower position limit.
        acceleration_min: ``a_min < 0`` [m/s²]; ``|a_min|`` also brakes towards the upper
            limit; default ``-acceleration_max``.
        recovery_rate: ``ω`` [1/s] of the return past a limit (see `shape_box`).
        activation: Distance to a limit [m] beyond which that side is inactive; ``.inf``:
            always active (thesis).
        braking_fraction: ``κ ∈ (0, 1]``: part of the deceleration the velocity shaping plans
            to brake with (1: the thesis; e.g. 0.9 leaves a margin for tracking errors).
    """

    velocity_max: float = Field(default=math.inf, ge=0.0)
    velocity_min: float | None = Field(default=None, le=0.0)
    acceleration_max: float = Field(gt=0.0)
    acceleration_min: float | None = Field(default=None, lt=0.0)
    recovery_rate: float = Field(default=DEFAULT_RECOVERY_RATE, gt=0.0, allow_inf_nan=False)
    activation: float = Field(default=math.inf, ge=0.0)
    braking_fraction: float = Field(default=1.0, gt=0.0, le=1.0)

    @model_validator(mode="after")
    def _no_nan(self) -> LinearMotionLimitsConfig:
        for key in ("velocity_max", "velocity_min", "acceleration_max", "acceleration_min"):
            value = getattr(self, key)
            if value is not None and math.isnan(value):
                raise ValueError(f"{key}: NaN is not a limit")
        return self

    def motion_kwargs(self) -> dict[str, float]:
        """Keyword arguments of `make_limits` (velocity, acceleration, recovery, activation, κ)."""
        return {
            "v_max": self.velocity_max,
            "v_min": -self.velocity_max if self.velocity_min is None else self.velocity_min,
            "a_max": self.acceleration_max,
            "a_min": -self.acceleration_max if self.acceleration_min is None else self.acceleration_min,
            "recovery_rate": self.recovery_rate,
            "activation": self.activation,
            "braking_fraction": self.braking_fraction,
        }


class AngularMotionLimitsConfig(LinearMotionLimitsConfig):
    """Velocity, acceleration and recovery keys of a rotational row [rad/s, rad/s²].

    Same keys as `LinearMotionLimitsConfig`; YAML may write angles as ``{deg: ...}``;
    ``activation`` is an angle [rad].
    """

    velocity_max: Angle = Field(default=math.inf, ge=0.0)
    velocity_min: Angle | None = Field(default=None, le=0.0)
    acceleration_max: Angle = Field(gt=0.0)
    acceleration_min: Angle | None = Field(default=None, lt=0.0)
    activation: Angle = Field(default=math.inf, ge=0.0)
