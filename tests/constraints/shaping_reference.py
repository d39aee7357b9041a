"""The box shaping as first written (before the per-cycle rewrite): a reference for tests.

`reference_shape_box` is the earlier implementation of `service.constraints.shaping.shape_box`,
step by step as the module docstring lists the terms (mask for ``s < 0``, stand-in 0 for a
missing limit). The current implementation must agree with it.
"""

from __future__ import annotations

import math

import numpy as np

from service.constraints.shaping import ShapingLimits
from service.errors import ShapeError, check_shape
from service.model.snapshot import FloatArray


class ReferenceWork:
    """Scratch buffers of `shape_box` for ``m`` rows (keep one per constraint: no allocation).

    Both sides are processed in one pass over ``2m`` stacked entries (the upper side, then the
    mirrored lower side). The per-side constants derived from a `ShapingLimits` are cached and
    recomputed only when another limits object is passed.
    """

    def __init__(self, m: int) -> None:
        self.m = m
        n = 2 * m
        self.c2, self.v2, self.d, self.t, self.x, self.s, self.e, self.y, self.out = (
            np.zeros(n) for _ in range(9)
        )
        self.mask = np.zeros(n, dtype=bool)
        self.conflict = np.zeros(m, dtype=bool)
        self._limits: ShapingLimits | None = None
        # Per-side constants (stacked): limit as an upper bound (finite stand-in), whether there
        # is none, velocity limit towards it, 1/braking, acceleration range, return law gains,
        # activation distances.
        self.limit, self.vlim, self.inv_brake, self.top, self.bottom, self.top_fin = (
            np.zeros(n) for _ in range(6)
        )
        self.half_omega, self.minus_two_omega, self.act = (np.zeros(n) for _ in range(3))
        self.no_limit = np.zeros(n, dtype=bool)
        self.has_limit = np.ones(n, dtype=bool)
        self.any_no_limit = False
        self.any_activation = False

    def prepare(self, lim: ShapingLimits) -> None:
        """Cache the stacked per-side constants of ``lim`` (no-op for the cached object)."""
        if lim is self._limits:
            return
        m = self.m
        if lim.dim != m:
            raise ShapeError(f"work: expected limits for {m} rows, got {lim.dim}")
        up, lo = slice(0, m), slice(m, 2 * m)
        self.limit[up], self.limit[lo] = lim.c_max, -lim.c_min
        np.logical_not(np.isfinite(self.limit), out=self.no_limit)
        np.logical_not(self.no_limit, out=self.has_limit)
        self.limit[self.no_limit] = 0.0
        self.any_no_limit = bool(self.no_limit.any())
        self.vlim[up], self.vlim[lo] = lim.v_max, -lim.v_min
        kappa = np.concatenate([lim.braking_fraction, lim.braking_fraction])
        brake = kappa * np.concatenate([-lim.a_min, lim.a_max])
        self.inv_brake[:] = 1.0 / brake  # inf -> 0: no velocity shaping, term 1 alone
        self.top[up], self.top[lo] = lim.a_max, -lim.a_min
        self.bottom[up], self.bottom[lo] = lim.a_min, -lim.a_max
        np.minimum(self.top, 1e200, out=self.top_fin)
        omega = np.concatenate([lim.recovery_rate, lim.recovery_rate])
        self.half_omega[:] = 0.5 * omega
        self.minus_two_omega[:] = -2.0 * omega
        self.act[up], self.act[lo] = lim.activation, lim.activation
        self.any_activation = bool(np.isfinite(self.act).any())
        self._limits = lim


def reference_shape_box(
    c: FloatArray,
    dc: FloatArray,
    limits: ShapingLimits,
    dt: float,
    *,
    out_lo: FloatArray | None = None,
    out_hi: FloatArray | None = None,
    work: ReferenceWork | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Admissible acceleration box ``[c̈_min, c̈_max]`` of every row (eq. 4.4-4.12, see module).

    Args:
        c: Coordinates ``c ∈ R^m`` [m or rad].
        dc: Rates ``ċ ∈ R^m``.
        limits: Row limits (`make_limits`).
        dt: Control period ``δt`` [s], ``> 0``.
        out_lo: Buffer for ``c̈_min`` (shape (m,)); allocated if omitted.
        out_hi: Buffer for ``c̈_max`` (shape (m,)); allocated if omitted.
        work: Scratch buffers for m rows; allocated if omitted (pass one in the control loop).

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
    w = ReferenceWork(m) if work is None else work
    if w.m != m:
        raise ShapeError(f"work: expected buffers for {m} rows, got {w.m}")
    w.prepare(limits)
    c2, v2, d, t, x, s, e, y, out, mask = w.c2, w.v2, w.d, w.t, w.x, w.s, w.e, w.y, w.out, w.mask
    # Stack the upper side (c, ċ) and the mirrored lower side (-c, -ċ); distance to the limit.
    c2[:m] = c
    np.negative(c, out=c2[m:])
    v2[:m] = dc
    np.negative(dc, out=v2[m:])
    np.subtract(w.limit, c2, out=d)
    # Term 1 (eq. 4.5): x = 2 (d - v δt) / δt².
    np.multiply(v2, dt, out=t)
    np.subtract(d, t, out=x)
    x *= 2.0 / (dt * dt)
    # Term 3: y* = s / (δt/2 + sqrt(δt²/4 + s/b)), s = 2d - v δt; bound (y* - v)/δt where s ≥ 0.
    np.multiply(d, 2.0, out=s)
    s -= t
    np.maximum(s, 0.0, out=e)
    np.multiply(e, w.inv_brake, out=y)
    y += 0.25 * dt * dt
    np.sqrt(y, out=y)
    y += 0.5 * dt
    np.divide(e, y, out=y)
    y -= v2
    y /= dt
    np.less(s, 0.0, out=mask)
    if mask.any():
        np.copyto(y, math.inf, where=mask)
    np.minimum(x, y, out=out)
    if w.any_no_limit:
        np.copyto(out, math.inf, where=w.no_limit)  # no position limit: no position terms
    # Term 2 (eq. 4.4): (v_lim - v) / δt.
    np.subtract(w.vlim, v2, out=t)
    t /= dt
    np.minimum(out, t, out=out)
    # Past the limit (d < 0): min(-2ω (v + r(e)), (v_lim - v)/δt), r = min(ω e / 2, sqrt(a_top e)).
    np.less(d, 0.0, out=mask)
    if w.any_no_limit:
        np.logical_and(mask, w.has_limit, out=mask)  # the stand-in distance of no limit is not "past"
    if mask.any():
        np.negative(d, out=e)
        np.maximum(e, 0.0, out=e)
        np.multiply(w.top_fin, e, out=y)
        np.sqrt(y, out=y)
        np.multiply(w.half_omega, e, out=s)
        np.minimum(s, y, out=s)
        s += v2
        s *= w.minus_two_omega
        np.minimum(s, t, out=s)
        np.copyto(out, s, where=mask)
    # Acceleration range (eq. 4.11-4.12), then activation.
    np.minimum(out, w.top, out=out)
    np.maximum(out, w.bottom, out=out)
    if w.any_activation:
        np.greater(d, w.act, out=mask)
        np.logical_or(mask, w.no_limit, out=mask)  # no position limit: beyond any activation
        np.copyto(out, math.inf, where=mask)
    hi[:] = out[:m]
    np.negative(out[m:], out=lo)
    # Feasibility: a conflict (both sides violated at once) is split in the middle.
    np.greater(lo, hi, out=w.conflict)
    if w.conflict.any():
        mid = x[:m]
        np.add(lo, hi, out=mid, where=w.conflict)  # conflicting rows have finite bounds
        np.multiply(mid, 0.5, out=mid, where=w.conflict)
        np.copyto(lo, mid, where=w.conflict)
        np.copyto(hi, mid, where=w.conflict)
    return lo, hi
