"""Waypoint paths of the TIMC task (thesis ch. 5.1.3-5.1.4, 5.2): given points or a phantom spiral.

A `TimcPath` holds the waypoints ``x_1 … x_nw`` [m], the outward surface normal at each (the
tool axis is ``-n``; optional) and the remaining path length ``Σ_{i≥w} ‖x_{i+1} - x_i‖`` from each
waypoint to the last, the sum of eq. 5.11.
"""

from __future__ import annotations

import functools
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from service.config.base import StrictModel
from service.errors import ConfigError
from service.model.snapshot import FloatArray


class TimcPath:
    """Waypoints, normals and remaining lengths.

    Args:
        points: ``(n_w, 3)`` waypoints [m], world.
        normals: ``(n_w, 3)`` outward unit surface normals, or ``None``.

    Attributes:
        points: ``(n_w, 3)`` [m].
        normals: ``(n_w, 3)`` or ``None``.
        tool_axes: ``(n_w, 3)`` desired tool z axes ``-n`` or ``None``.
        remaining: ``(n_w,)`` path length from waypoint ``w`` to the last [m].
        cumulative: ``(n_w,)`` path length from the first waypoint to ``w`` [m].
    """

    def __init__(self, points: FloatArray, normals: FloatArray | None = None) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
            raise ConfigError(f"path.points: expected shape (n ≥ 1, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ConfigError("path.points: non-finite values")
        self.points = pts.copy()
        self.normals: FloatArray | None = None
        self.tool_axes: FloatArray | None = None
        if normals is not None:
            nrm = np.asarray(normals, dtype=float)
            if nrm.shape != pts.shape:
                raise ConfigError(f"path.normals: expected shape {pts.shape}, got {nrm.shape}")
            norm = np.linalg.norm(nrm, axis=1)
            if np.any(norm < 1e-9) or not np.all(np.isfinite(norm)):
                raise ConfigError("path.normals: every normal must be finite and non-zero")
            self.normals = nrm / norm[:, None]
            self.tool_axes = -self.normals
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self.cumulative = np.concatenate([[0.0], np.cumsum(seg)])
        self.remaining = self.cumulative[-1] - self.cumulative

    def smoothed_tool_axes(self, sigma: float) -> FloatArray | None:
        """Tool axes low-pass filtered along the path (a Gaussian window in arc length).

        A recorded surface (thesis model 3) has normals that jump from face to face; the tool is
        meant to be perpendicular to the underlying surface, not to the recording noise. Each
        axis is replaced by the normalised Gaussian-weighted mean ``Σ_j g(s_j - s_i) a_j`` with
        ``g(d) = exp(-d²/(2σ²))`` over the waypoints within ``4σ`` of arc length; the filter
        depends on the path only (time invariant), so it can be done once.

        Args:
            sigma: Standard deviation of the window [m] of arc length; 0: the axes unchanged.

        Returns:
            ``(n_w, 3)`` unit axes (a new array), or ``None`` without normals.

        Raises:
            ConfigError: If ``sigma < 0`` or an averaged axis vanishes (opposite normals).
        """
        if self.tool_axes is None:
            return None
        if sigma < 0.0 or not np.isfinite(sigma):
            raise ConfigError(f"orientation smoothing: expected sigma >= 0 [m], got {sigma}")
        if sigma == 0.0:
            return self.tool_axes.copy()
        s, a = self.cumulative, self.tool_axes
        lo = np.searchsorted(s, s - 4.0 * sigma, side="left")
        hi = np.searchsorted(s, s + 4.0 * sigma, side="right")
        out = np.empty_like(a)
        for i in range(self.n):
            w = np.exp(-0.5 * ((s[lo[i]:hi[i]] - s[i]) / sigma) ** 2)
            m = w @ a[lo[i]:hi[i]]
            norm = float(np.linalg.norm(m))
            if norm < 1e-9:
                raise ConfigError(f"orientation smoothing: the mean axis at waypoint {i} vanishes")
            out[i] = m / norm
        return out

    @property
    def n(self) -> int:
        """Number of waypoints ``n_w``."""
        return int(self.points.shape[0])

    @property
    def length(self) -> float:
        """Total path length [m]."""
        return float(self.cumulative[-1])


class TimcPointsPathConfig(StrictModel):
    """Waypoints given in the YAML.

    Attributes:
        kind: ``points``.
        points: Waypoints [m], world.
        normals: Outward surface normals (tool axis ``-n``); needed by the orientation rows.
    """

    kind: Literal["points"]
    points: list[list[float]] = Field(min_length=1)
    normals: list[list[float]] | None = None

    def build(self) -> TimcPath:
        """The path."""
        nrm = None if self.normals is None else np.array(self.normals, dtype=float)
        return TimcPath(np.array(self.points, dtype=float), nrm)


class TimcPhantomPathConfig(StrictModel):
    """The spiral scanning path on a generated phantom (`geometry.phantom`).

    Attributes:
        kind: ``phantom_spiral``.
        variant: ``smooth`` (thesis model 1) or ``noisy`` (model 3: noise, steps, holes).
        centre: Dome centre [m] (thesis: prone, about 0.11 m above the base plane).
        radius: Dome base radius [m].
        height: Dome depth [m].
        n_w: Number of waypoints (before dropping those in holes).
        turns: Spiral turns.
        r_min: Spiral start radius [m].
        r_max: Spiral end radius [m].
        outward: From the apex outwards.
        seed: Noise seed of the noisy variant.
    """

    kind: Literal["phantom_spiral"]
    variant: Literal["smooth", "noisy"] = "smooth"
    centre: tuple[float, float, float] = (0.65, 0.0, 0.11)
    radius: float = Field(default=0.08, gt=0.0)
    height: float = Field(default=0.045, gt=0.0)
    n_w: int = Field(default=400, ge=2)
    turns: float = Field(default=3.0, gt=0.0)
    r_min: float = Field(default=0.006, ge=0.0)
    r_max: float = Field(default=0.045, gt=0.0)
    outward: bool = True
    seed: int = 3

    @model_validator(mode="after")
    def _radii(self) -> TimcPhantomPathConfig:
        if not self.r_min < self.r_max <= self.radius:
            raise ValueError(
                f"expected r_min < r_max <= radius, got {self.r_min}, {self.r_max}, {self.radius}"
            )
        return self

    def build(self) -> TimcPath:
        """The path (generated once per distinct configuration)."""
        pts, nrm = _phantom_path(self)
        return TimcPath(pts, nrm)


@functools.lru_cache(maxsize=8)
def _phantom_path(cfg: TimcPhantomPathConfig) -> tuple[FloatArray, FloatArray]:
    from geometry.phantom import PhantomSpec, make_phantom, spiral_path

    spec = PhantomSpec(centre=cfg.centre, radius=cfg.radius, height=cfg.height, seed=cfg.seed)
    mesh = make_phantom(cfg.variant, spec)
    path = spiral_path(mesh, n_w=cfg.n_w, turns=cfg.turns, r_min=cfg.r_min, r_max=cfg.r_max,
                       centre=(cfg.centre[0], cfg.centre[1]), outward=cfg.outward)
    return path.points, path.normals


TimcPathConfig = Annotated[TimcPointsPathConfig | TimcPhantomPathConfig, Field(discriminator="kind")]
"""A TIMC path, selected by ``kind``."""
