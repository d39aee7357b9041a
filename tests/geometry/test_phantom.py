"""Generated scanning phantom and spiral path (thesis ch. 5.2)."""

from __future__ import annotations

import numpy as np
import pytest

from geometry.phantom import (
    PhantomError,
    PhantomSpec,
    ScanPath,
    make_phantom,
    spiral_path,
    turn_angles,
)


@pytest.fixture(scope="module")
def smooth():  # type: ignore[no-untyped-def]
    mesh = make_phantom("smooth")
    return mesh, spiral_path(mesh)


@pytest.fixture(scope="module")
def noisy():  # type: ignore[no-untyped-def]
    mesh = make_phantom("noisy")
    return mesh, spiral_path(mesh)


def test_smooth_dome_on_analytic_surface(smooth) -> None:  # type: ignore[no-untyped-def]
    mesh, path = smooth
    spec = PhantomSpec()
    cx, cy, cz = spec.centre
    assert path.points.shape == (400, 3)
    # waypoints lie on the ellipsoid (x-cx)²/R² + (y-cy)²/R² + (z - z_wall)²/h² = 1 (mesh chord error)
    z_wall = cz - 0.5 * spec.height
    p = path.points
    rho2 = ((p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2) / spec.radius**2
    lhs = rho2 + ((p[:, 2] - z_wall) / spec.height) ** 2
    np.testing.assert_allclose(lhs, 1.0, atol=2e-3)
    # centred about 0.11 m above the base plane
    assert abs(0.5 * (mesh.vertices[:, 2].min() + mesh.vertices[:, 2].max()) - cz) < 0.025
    # normals: unit, outward (away from the dome centre), close to the analytic gradient
    g = np.column_stack([(p[:, 0] - cx) / spec.radius**2, (p[:, 1] - cy) / spec.radius**2,
                         (p[:, 2] - z_wall) / spec.height**2])
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.sum(g * path.normals, axis=1), -1, 1))).max() < 2.0
    # uniform spacing, no abrupt turns
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert seg.max() / seg.min() < 1.1
    assert path.length == pytest.approx(seg.sum())


def test_tool_frames_along_normal_and_perpendicular_to_path(smooth) -> None:  # type: ignore[no-untyped-def]
    _, path = smooth
    R = path.rotations
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R[:, :, 2], -path.normals, atol=1e-12)  # tool axis = -n
    d = np.gradient(path.points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # tool axis perpendicular to the path direction (to the chord error of the spacing)
    assert np.abs(np.sum(R[:, :, 2] * d, axis=1)).max() < 0.05
    # x along the path direction
    assert np.sum(R[:, :, 0] * d, axis=1).min() > 0.99


def test_noisy_variant_has_holes_and_abrupt_normals(smooth, noisy) -> None:  # type: ignore[no-untyped-def]
    m_s, p_s = smooth
    m_n, p_n = noisy
    assert len(m_n.faces) < len(m_s.faces)  # holes
    assert len(p_n.points) < 400  # waypoints in holes dropped
    seg = np.linalg.norm(np.diff(p_n.points, axis=0), axis=1)
    assert seg.max() > 2.5 * np.median(seg)  # uneven spacing at the holes
    def jump(p: ScanPath) -> np.ndarray:
        c = np.clip(np.sum(p.normals[1:] * p.normals[:-1], axis=1), -1, 1)
        return np.asarray(np.degrees(np.arccos(c)))

    assert jump(p_s).max() < 3.0
    assert jump(p_n).max() > 30.0
    assert np.degrees(turn_angles(p_n.points)).max() > 3 * np.degrees(turn_angles(p_s.points)).max()
    # deterministic for a seed
    again = spiral_path(make_phantom("noisy"))
    np.testing.assert_array_equal(again.points, p_n.points)


def test_projection_hits_and_misses() -> None:
    mesh = make_phantom("smooth")
    pts, nrm, hit = mesh.project_down(np.array([[0.65, 0.0], [2.0, 0.0]]))
    assert hit.tolist() == [True, False]
    assert pts[0, 2] == pytest.approx(0.11 + 0.0225, abs=1e-4)  # apex
    np.testing.assert_allclose(nrm[0], [0, 0, 1], atol=1e-3)
    hanging = make_phantom("smooth", PhantomSpec(hanging=True))
    pts, nrm, _ = hanging.project_down(np.array([[0.65, 0.0]]))
    assert pts[0, 2] == pytest.approx(0.11 - 0.0225, abs=1e-4)
    np.testing.assert_allclose(nrm[0], [0, 0, -1], atol=1e-3)
    with pytest.raises(PhantomError):
        make_phantom("bumpy")  # type: ignore[arg-type]
    with pytest.raises(PhantomError):
        spiral_path(mesh, n_w=1)
