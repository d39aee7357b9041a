"""Generated breast-scanning phantom and its spiral path (thesis ch. 5.2, Table 5.2-5.3).

The phantom is a triangulated height field ``z = h(x, y)``: a breast-like ellipsoidal dome on a
chest-wall plane, centred about 0.11 m above the robot's base plane (thesis ch. 5.2: "prone
position centered to a height of about 110 mm"). ``hanging=True`` models the prone patient
literally (apex down, scanned from below); the default ``hanging=False`` mounts the same shape
apex up on a table in front of the robot, because an LBR iiwa cannot point its flange upwards at
0.1 m above its base plane without exceeding the ±120° of joint 6 (the tool-up path was checked
by inverse kinematics: up to 0.1 m position error). Two variants:

- ``smooth`` (like the thesis's model 1): an ellipsoidal dome, smooth vertex normals, no
  discontinuities in the projected path.
- ``noisy`` (like model 3, a poorly recorded 3-D camera scan): the same dome with per-vertex noise,
  a few abrupt steps (ridges) and holes (faces removed); face normals are used, so normals change
  abruptly, and waypoints whose projection falls in a hole are dropped (uneven spacing).

The path is an Archimedean spiral in the horizontal plane, projected vertically onto the surface
and resampled to ``n_w`` waypoints (uniform arc length on the smooth variant). Each waypoint has
an orientation: tool z axis along the inward surface normal (``-n``), tool x axis along the path
direction made perpendicular to the normal, ``y = z × x``.

Only numpy; world frame = robot base frame [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

PhantomVariant = Literal["smooth", "noisy"]
"""Phantom variants."""


class PhantomError(ValueError):
    """Invalid phantom or path parameters."""


@dataclass(frozen=True)
class PhantomSpec:
    """Shape and placement of the phantom.

    Attributes:
        centre: Centre of the dome ``(x, y, z)`` [m], world; ``z`` is midway between the apex
            and the chest-wall plane (thesis: about 0.11 m above the robot base).
        radius: Base radius of the dome [m].
        height: Depth of the dome below the chest wall [m].
        spacing: Grid spacing of the mesh [m].
        noise_std: ``noisy``: standard deviation of the vertex noise [m].
        step_height: ``noisy``: height of the abrupt steps [m].
        n_holes: ``noisy``: number of holes.
        hole_radius: ``noisy``: radius of each hole [m].
        seed: ``noisy``: random seed.
        hanging: Apex down (prone patient, scanned from below) instead of up.
    """

    centre: tuple[float, float, float] = (0.65, 0.0, 0.11)
    radius: float = 0.08
    height: float = 0.045
    spacing: float = 0.0015
    noise_std: float = 0.0004
    step_height: float = 0.003
    n_holes: int = 4
    hole_radius: float = 0.005
    seed: int = 3
    hanging: bool = False


@dataclass(frozen=True)
class Mesh:
    """A triangulated height field over a regular grid.

    Attributes:
        vertices: ``(n_v, 3)`` [m].
        faces: ``(n_f, 3)`` vertex indices, counter-clockwise seen from above.
        face_normals: ``(n_f, 3)`` unit outward normals (away from the body).
        vertex_normals: ``(n_v, 3)`` unit outward normals (area-weighted).
        grid_origin: ``(x0, y0)`` of the grid [m].
        spacing: Grid spacing [m].
        shape: Grid vertices per axis ``(nx, ny)``.
        face_of_cell: ``(nx-1, ny-1, 2)`` index of the two faces of each cell, -1 if absent.
        smooth: Interpolate vertex normals (True) or use face normals (False).
    """

    vertices: FloatArray
    faces: IntArray
    face_normals: FloatArray
    vertex_normals: FloatArray
    grid_origin: tuple[float, float]
    spacing: float
    shape: tuple[int, int]
    face_of_cell: IntArray
    smooth: bool

    def project_down(self, xy: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """Project points vertically onto the surface (a vertical ray per point).

        Args:
            xy: ``(n, 2)`` horizontal positions [m].

        Returns:
            ``(points (n, 3), normals (n, 3), hit (n,))``; rows without a hit (outside the mesh or
            in a hole) are NaN.
        """
        xy = np.asarray(xy, dtype=float)
        n = xy.shape[0]
        pts = np.full((n, 3), np.nan)
        nrm = np.full((n, 3), np.nan)
        hit = np.zeros(n, dtype=bool)
        nx, ny = self.shape
        u = (xy[:, 0] - self.grid_origin[0]) / self.spacing
        w = (xy[:, 1] - self.grid_origin[1]) / self.spacing
        i = np.floor(u).astype(int)
        j = np.floor(w).astype(int)
        inside = (i >= 0) & (j >= 0) & (i < nx - 1) & (j < ny - 1)
        for k in np.flatnonzero(inside):
            fu, fw = u[k] - i[k], w[k] - j[k]
            upper = fu + fw > 1.0
            f = int(self.face_of_cell[i[k], j[k], 1 if upper else 0])
            if f < 0:
                continue
            a, b, c = self.faces[f]
            # barycentric weights in the cell's parameter plane
            if not upper:  # triangle (i,j), (i+1,j), (i,j+1)
                wts = (1.0 - fu - fw, fu, fw)
            else:  # triangle (i+1,j+1), (i,j+1), (i+1,j)
                wts = (fu + fw - 1.0, 1.0 - fu, 1.0 - fw)
            p = wts[0] * self.vertices[a] + wts[1] * self.vertices[b] + wts[2] * self.vertices[c]
            pts[k] = p
            if self.smooth:
                m = (wts[0] * self.vertex_normals[a] + wts[1] * self.vertex_normals[b]
                     + wts[2] * self.vertex_normals[c])
                nrm[k] = m / np.linalg.norm(m)
            else:
                nrm[k] = self.face_normals[f]
            hit[k] = True
        return pts, nrm, hit


def _dome_height(spec: PhantomSpec, x: FloatArray, y: FloatArray) -> FloatArray:
    """Ellipsoidal dome on the chest wall: ``z = z_wall ± h √(1 - ρ²/R²)`` (NaN outside)."""
    cx, cy, cz = spec.centre
    sign = -1.0 if spec.hanging else 1.0
    z_wall = cz - sign * 0.5 * spec.height
    rho2 = ((x - cx) ** 2 + (y - cy) ** 2) / spec.radius**2
    with np.errstate(invalid="ignore"):
        z = z_wall + sign * spec.height * np.sqrt(1.0 - rho2)
    return np.where(rho2 <= 1.0, z, np.nan)


def make_phantom(variant: PhantomVariant = "smooth", spec: PhantomSpec | None = None) -> Mesh:
    """Generate the phantom mesh.

    Args:
        variant: ``smooth`` (model 1) or ``noisy`` (model 3).
        spec: Shape and placement; default `PhantomSpec()`.

    Returns:
        The mesh.

    Raises:
        PhantomError: On an unknown variant or non-positive sizes.
    """
    spec = PhantomSpec() if spec is None else spec
    if variant not in ("smooth", "noisy"):
        raise PhantomError(f"variant: expected 'smooth' or 'noisy', got {variant!r}")
    if not (spec.radius > 0 and spec.height > 0 and 0 < spec.spacing < spec.radius):
        raise PhantomError(
            f"radius, height > 0 and 0 < spacing < radius expected, got {spec.radius}, "
            f"{spec.height}, {spec.spacing}"
        )
    cx, cy, _ = spec.centre
    n_half = math.ceil(spec.radius / spec.spacing)
    ticks = np.arange(-n_half, n_half + 1) * spec.spacing
    gx, gy = np.meshgrid(cx + ticks, cy + ticks, indexing="ij")
    nx, ny = gx.shape
    gz = _dome_height(spec, gx, gy)
    noisy = variant == "noisy"
    rng = np.random.default_rng(spec.seed)
    if noisy:
        gz = gz + rng.normal(0.0, spec.noise_std, gz.shape)
        # abrupt steps: three straight "seams" where two recordings were merged badly
        for ang, off in ((0.3, 0.012), (1.9, -0.02), (2.8, 0.03)):
            d = (gx - cx) * math.cos(ang) + (gy - cy) * math.sin(ang) - off
            gz = gz + np.where(d > 0.0, spec.step_height, 0.0)
    z_wall = spec.centre[2] + (0.5 if spec.hanging else -0.5) * spec.height
    verts = np.stack([gx.ravel(), gy.ravel(), np.where(np.isfinite(gz), gz, z_wall).ravel()], axis=1)
    valid = np.isfinite(gz)
    holes: list[tuple[float, float]] = []
    if noisy:
        for _ in range(spec.n_holes):
            r = spec.radius * math.sqrt(rng.uniform(0.05, 0.6))
            a = rng.uniform(0.0, 2.0 * math.pi)
            holes.append((cx + r * math.cos(a), cy + r * math.sin(a)))

    def idx(i: int | IntArray, j: int | IntArray) -> IntArray:
        return np.asarray(i * ny + j, dtype=np.int64)

    ii, jj = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    tri_lo = np.stack([idx(ii, jj), idx(ii + 1, jj), idx(ii, jj + 1)], axis=-1)
    tri_hi = np.stack([idx(ii + 1, jj + 1), idx(ii, jj + 1), idx(ii + 1, jj)], axis=-1)
    ok_lo = valid[ii, jj] & valid[ii + 1, jj] & valid[ii, jj + 1]
    ok_hi = valid[ii + 1, jj + 1] & valid[ii, jj + 1] & valid[ii + 1, jj]
    if holes:
        mx = gx[ii, jj] + 0.5 * spec.spacing
        my = gy[ii, jj] + 0.5 * spec.spacing
        for hx, hy in holes:
            in_hole = (mx - hx) ** 2 + (my - hy) ** 2 < spec.hole_radius**2
            ok_lo &= ~in_hole
            ok_hi &= ~in_hole
    face_of_cell = np.full((nx - 1, ny - 1, 2), -1, dtype=np.int64)
    faces_list = [tri_lo[ok_lo], tri_hi[ok_hi]]
    n_lo = int(ok_lo.sum())
    face_of_cell[..., 0][ok_lo] = np.arange(n_lo)
    face_of_cell[..., 1][ok_hi] = n_lo + np.arange(int(ok_hi.sum()))
    faces = np.concatenate(faces_list, axis=0).astype(np.int64)
    p0, p1, p2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    cross = np.cross(p1 - p0, p2 - p0)  # +z for counter-clockwise seen from above
    area2 = np.linalg.norm(cross, axis=1)
    sign = -1.0 if spec.hanging else 1.0
    fn = sign * cross / area2[:, None]  # outward, away from the body
    vn = np.zeros_like(verts)
    for c in range(3):
        np.add.at(vn, faces[:, c], sign * cross)
    norm = np.linalg.norm(vn, axis=1)
    used = norm > 0.0
    vn[used] /= norm[used, None]
    return Mesh(
        vertices=verts,
        faces=faces,
        face_normals=fn,
        vertex_normals=vn,
        grid_origin=(float(gx[0, 0]), float(gy[0, 0])),
        spacing=spec.spacing,
        shape=(nx, ny),
        face_of_cell=face_of_cell,
        smooth=not noisy,
    )


@dataclass(frozen=True)
class ScanPath:
    """Waypoints of a scanning path.

    Attributes:
        points: ``(n, 3)`` positions on the surface [m].
        normals: ``(n, 3)`` unit outward surface normals.
        rotations: ``(n, 3, 3)`` tool orientations (columns: tool x, y, z in world axes).
        planar: ``(n, 2)`` the unprojected spiral points [m].
    """

    points: FloatArray
    normals: FloatArray
    rotations: FloatArray
    planar: FloatArray

    @property
    def length(self) -> float:
        """Total path length [m]."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


def tool_rotations(points: FloatArray, normals: FloatArray) -> FloatArray:
    """Tool frames along a path: ``z = -n``, ``x`` = path direction ⟂ ``n``, ``y = z × x``.

    Args:
        points: ``(n, 3)`` path points [m], n ≥ 2.
        normals: ``(n, 3)`` unit outward normals.

    Returns:
        ``(n, 3, 3)`` rotation matrices.
    """
    n = points.shape[0]
    if n < 2:
        raise PhantomError(f"a path needs at least 2 points, got {n}")
    tang = np.gradient(points, axis=0)
    z = -normals
    x = tang - np.sum(tang * z, axis=1, keepdims=True) * z
    xn = np.linalg.norm(x, axis=1)
    bad = xn < 1e-12
    if np.any(bad):  # direction along the normal: any perpendicular axis
        alt = np.cross(z[bad], np.array([0.0, 1.0, 0.0]))
        x[bad] = alt
        xn[bad] = np.linalg.norm(alt, axis=1)
    x /= xn[:, None]
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def spiral_path(
    mesh: Mesh,
    *,
    n_w: int = 400,
    turns: float = 3.0,
    r_min: float = 0.006,
    r_max: float = 0.045,
    centre: tuple[float, float] | None = None,
    outward: bool = True,
    dense: int = 20000,
) -> ScanPath:
    """Spiral of ``n_w`` waypoints projected onto the mesh (vertical rays).

    The spiral ``ρ = r_min + (r_max - r_min) θ / (2π turns)`` is sampled densely, projected, and
    resampled at ``n_w`` points of equal arc length on the surface; samples whose rays miss the
    mesh (holes) are dropped afterwards, so the noisy phantom has fewer, unevenly spaced points.

    Args:
        mesh: The phantom.
        n_w: Number of waypoints before dropping misses (thesis: 400).
        turns: Number of turns.
        r_min: Start radius [m].
        r_max: End radius [m].
        centre: Spiral centre ``(x, y)`` [m]; default the mesh centre.
        outward: From the apex outwards (True) or inwards.
        dense: Number of dense samples.

    Returns:
        The path.

    Raises:
        PhantomError: On invalid parameters or fewer than 2 surviving waypoints.
    """
    if n_w < 2 or turns <= 0 or not 0 <= r_min < r_max:
        raise PhantomError(f"n_w ≥ 2, turns > 0, 0 ≤ r_min < r_max expected, got {n_w}, {turns}, "
                           f"{r_min}, {r_max}")
    if centre is None:
        nx, ny = mesh.shape
        centre = (mesh.grid_origin[0] + 0.5 * (nx - 1) * mesh.spacing,
                  mesh.grid_origin[1] + 0.5 * (ny - 1) * mesh.spacing)
    th = np.linspace(0.0, 2.0 * math.pi * turns, dense)
    rho = r_min + (r_max - r_min) * th / th[-1]
    if not outward:
        rho = rho[::-1]
        th = th[::-1]
    xy = np.stack([centre[0] + rho * np.cos(th), centre[1] + rho * np.sin(th)], axis=1)
    # arc length on the smooth envelope (holes bridged by the planar distance)
    p_dense, _, hit_dense = mesh.project_down(xy)
    z = np.interp(np.arange(dense), np.flatnonzero(hit_dense), p_dense[hit_dense, 2])
    p3 = np.column_stack([xy, z])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p3, axis=0), axis=1))])
    s_w = np.linspace(0.0, s[-1], n_w)
    xy_w = np.column_stack([np.interp(s_w, s, xy[:, 0]), np.interp(s_w, s, xy[:, 1])])
    pts, nrm, hit = mesh.project_down(xy_w)
    if int(hit.sum()) < 2:
        raise PhantomError(f"only {int(hit.sum())} waypoints hit the mesh")
    pts, nrm, xy_w = pts[hit], nrm[hit], xy_w[hit]
    return ScanPath(points=pts, normals=nrm, rotations=tool_rotations(pts, nrm), planar=xy_w)


def turn_angles(points: FloatArray) -> FloatArray:
    """Direction change of a path at each interior point [rad], ``(n,)`` (0 at the ends)."""
    d = np.diff(points, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-15)
    c = np.clip(np.sum(d[:-1] * d[1:], axis=1), -1.0, 1.0)
    out = np.zeros(points.shape[0])
    out[1:-1] = np.arccos(c)
    return out
