"""Independent analytic references of the geometry tests: segment-box by feature enumeration,
segment-segment by stationary point and end projections.

Segment-box (a capsule-box distance is the segment-box distance minus the radius), in box
coordinates with half extents ``h``:

- **apart**: the nearest pair of a segment and a convex polytope joins a segment end to the box, or
  the segment to one of the 12 box edges (a segment interior facing a face interior is parallel to
  it, and then an end or an edge attains the same distance). Segment-segment nearest points follow
  the classic clamped solution of the 2x2 normal equations.
- **touching or penetrating**: inside the box the signed distance is ``max_i ±p_i(t) - h_i``, a
  maximum of six lines in the segment parameter ``t``; it is minimised exactly over the ends and
  the pairwise crossings of the lines. The nearest box point is on the face of that maximum.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from service.model.snapshot import FloatArray

_SIGNS = np.array([[sa, sb] for sa in (-1.0, 1.0) for sb in (-1.0, 1.0)])
_E0 = np.zeros((12, 3))
_E1 = np.zeros((12, 3))
for _k in range(3):
    _o = [i for i in range(3) if i != _k]
    for _m, (_sa, _sb) in enumerate(_SIGNS):
        _row = 4 * _k + _m
        _E0[_row, _o[0]] = _E1[_row, _o[0]] = _sa
        _E0[_row, _o[1]] = _E1[_row, _o[1]] = _sb
        _E0[_row, _k], _E1[_row, _k] = -1.0, 1.0
_PAIRS_J, _PAIRS_K = np.triu_indices(6, 1)


class SegmentBoxResult(NamedTuple):
    """Nearest points of segments and boxes, box coordinates.

    Attributes:
        distance: Signed distance of the segment to the box [m], shape (n,) (negative: the segment
            enters the box by that depth).
        segment_point: Point of the segment [m], shape (n, 3).
        box_point: Point of the box surface [m], shape (n, 3).
        direction: Unit direction from the segment into the box, shape (n, 3): towards the box
            point when apart, the inward normal of the nearest face when touching or inside.
    """

    distance: FloatArray
    segment_point: FloatArray
    box_point: FloatArray
    direction: FloatArray


def _dot(x: FloatArray, y: FloatArray) -> FloatArray:
    return np.einsum("...i,...i->...", x, y)


def segment_segment(p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray) -> tuple[
    FloatArray, FloatArray
]:
    """Parameters ``(s, t)`` of the nearest points ``p0 + s (p1 - p0)``, ``q0 + t (q1 - q0)``.

    Broadcasting batch over leading axes (last axis 3); the second segment must not be a point.
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = _dot(d1, d1), _dot(d2, d2)
    b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
    a, b, c = np.broadcast_arrays(a, b, c)
    pt = a <= 1e-300
    a_safe = np.where(pt, 1.0, a)
    denom = a * e - b * b
    ok = denom > 1e-14 * a_safe * e
    s = np.where(ok, np.clip((b * f - c * e) / np.where(ok, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e
    lo, hi = t < 0.0, t > 1.0
    s = np.where(lo, np.clip(-c / a_safe, 0.0, 1.0), np.where(hi, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    s = np.where(pt, 0.0, s)
    t = np.where(pt, np.clip(f / e, 0.0, 1.0), np.clip(t, 0.0, 1.0))
    return s, t


def segment_box(a: FloatArray, b: FloatArray, h: FloatArray) -> SegmentBoxResult:
    """Signed distance and nearest points of segments ``a``-``b`` to boxes ``[-h, h]``.

    Args:
        a: First segment ends in box coordinates [m], shape (n, 3).
        b: Second segment ends [m], shape (n, 3) (``a = b``: a point).
        h: Half edge lengths of the boxes [m], shape (n, 3), positive.

    Returns:
        The `SegmentBoxResult` of every row.
    """
    n = a.shape[0]
    d = b - a
    # Touching or penetrating: minimise the max of six lines alpha_j + beta_j t over [0, 1].
    alpha = np.concatenate((a - h, -a - h), axis=1)
    beta = np.concatenate((d, -d), axis=1)
    db = beta[:, _PAIRS_J] - beta[:, _PAIRS_K]
    ok = db != 0.0
    cross = np.where(ok, (alpha[:, _PAIRS_K] - alpha[:, _PAIRS_J]) / np.where(ok, db, 1.0), 0.0)
    cand = np.concatenate((np.zeros((n, 1)), np.ones((n, 1)), np.clip(cross, 0.0, 1.0)), axis=1)
    lines = alpha[:, None, :] + beta[:, None, :] * cand[:, :, None]
    fmax = lines.max(axis=2)
    best = fmax.argmin(axis=1)
    rows = np.arange(n)
    t_in = cand[rows, best]
    sd_in = fmax[rows, best]
    face = lines[rows, best].argmax(axis=1)
    axis = face % 3
    sign = np.where(face < 3, 1.0, -1.0)
    s_in = a + t_in[:, None] * d
    q_in = s_in.copy()
    q_in[rows, axis] = sign * h[rows, axis]
    u_in = np.zeros((n, 3))
    u_in[rows, axis] = -sign
    # Apart: segment ends against the box, the segment against the 12 edges.
    e0, e1 = _E0[None] * h[:, None, :], _E1[None] * h[:, None, :]
    s_e, t_e = segment_segment(a[:, None, :], b[:, None, :], e0, e1)
    ps = np.concatenate((a[:, None, :] + s_e[..., None] * d[:, None, :], a[:, None, :], b[:, None, :]),
                        axis=1)
    qs = np.concatenate((e0 + t_e[..., None] * (e1 - e0), np.clip(a, -h, h)[:, None, :],
                         np.clip(b, -h, h)[:, None, :]), axis=1)
    diff = qs - ps
    dist = np.sqrt(_dot(diff, diff))
    k = dist.argmin(axis=1)
    s_out, q_out, d_out = ps[rows, k], qs[rows, k], dist[rows, k]
    inside = sd_in <= 0.0
    d_safe = np.where(inside | (d_out <= 0.0), 1.0, d_out)
    u_out = (q_out - s_out) / d_safe[:, None]
    sel = inside[:, None]
    return SegmentBoxResult(
        np.where(inside, sd_in, d_out), np.where(sel, s_in, s_out), np.where(sel, q_in, q_out),
        np.where(sel, u_in, u_out),
    )


def point_segment(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Point of segment ``a``-``b`` nearest to ``p`` (projection, clamped)."""
    d = b - a
    den = float(d @ d)
    t = 0.0 if den == 0.0 else min(max(float((p - a) @ d) / den, 0.0), 1.0)
    return a + t * d


def nearest_segment_points(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> tuple[
    FloatArray, FloatArray
]:
    """Nearest points of two segments: the interior stationary point if it lies inside, else the
    best of the four end-to-segment projections (independent of FCL's and Ericsson's solutions)."""
    da, db = a1 - a0, b1 - b0
    M = np.array([[da @ da, -(da @ db)], [-(da @ db), db @ db]])
    rhs = np.array([(b0 - a0) @ da, -((b0 - a0) @ db)])
    cands = []
    if abs(np.linalg.det(M)) > 1e-14:
        s, t = np.linalg.solve(M, rhs)
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            cands.append((a0 + s * da, b0 + t * db))
    for p in (a0, a1):
        cands.append((p, point_segment(p, b0, b1)))
    for p in (b0, b1):
        cands.append((point_segment(p, a0, a1), p))
    return min(cands, key=lambda c: float(np.linalg.norm(c[1] - c[0])))
