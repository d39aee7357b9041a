"""A circle traced at constant angular speed, with analytic velocity and acceleration.

``θ(τ) = φ + ω τ`` with ``τ = t - t₀ - start_delay`` (held at ``φ`` before), optionally with a
smooth speed ramp of duration ``T``: ``θ̇ = ω s(τ/T)``, ``s(u) = 3u² - 2u³``. Then
``x = c + r (cos θ u + sin θ w)``, ``ẋ = r θ̇ t̂``, ``ẍ = r θ̈ t̂ - r θ̇² r̂`` with
``r̂ = cos θ u + sin θ w`` and ``t̂ = -sin θ u + cos θ w``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from service.config.base import Angle
from service.errors import ConfigError
from service.model.snapshot import FloatArray
from service.references.base import Reference, ReferenceConfigBase
from service.references.plane import PlaneName, plane_basis


class CircleReferenceConfig(ReferenceConfigBase):
    """YAML keys of a circle (thesis ch. 4.6.1: r = 0.35 m, ω = 0.314 rad/s).

    Attributes:
        kind: ``circle``.
        centre: Centre [m], world; omitted: chosen so the circle starts at the position at reset.
        radius: Radius [m] > 0.
        plane: ``xy``, ``yz``, ``zx`` (or reversed, reversing the sense); or give ``normal``.
        normal: Plane normal (right-handed sense of positive ``angular_speed``).
        angular_speed: ω [rad/s] (YAML may write ``{deg: ...}`` for deg/s); sign = sense.
        phase: Start angle φ [rad] from the plane's first axis.
        start_delay: Hold the start point this long after reset [s].
        ramp_time: Smooth ramp of the angular speed from 0 to ω [s]; 0: start at full speed.
    """

    kind: Literal["circle"]
    centre: list[float] | None = None
    radius: float = Field(gt=0.0)
    plane: PlaneName | None = None
    normal: list[float] | None = None
    angular_speed: Angle
    phase: Angle = 0.0
    start_delay: float = Field(default=0.0, ge=0.0)
    ramp_time: float = Field(default=0.0, ge=0.0)

    @model_validator(mode="after")
    def _check(self) -> CircleReferenceConfig:
        if self.centre is not None and len(self.centre) != 3:
            raise ValueError(f"centre: expected 3 values, got {len(self.centre)}")
        try:
            plane_basis(self.plane, self.normal)
        except ConfigError as exc:
            raise ValueError(str(exc)) from exc
        return self

    def build(self, dim: int, select: list[int] | None = None) -> CircleReference:
        """Create the reference (``dim`` must be 3)."""
        if dim != 3:
            raise ConfigError(f"reference: a circle is 3-dimensional, the task needs {dim}")
        u, w = plane_basis(self.plane, self.normal)
        return CircleReference(
            centre=None if self.centre is None else np.array(self.centre, dtype=float),
            radius=self.radius,
            u=u,
            w=w,
            angular_speed=self.angular_speed,
            phase=self.phase,
            start_delay=self.start_delay,
            ramp_time=self.ramp_time,
            max_speed=self.speed_limit,
        )


class CircleReference(Reference):
    """Circle in the plane spanned by orthonormal ``u``, ``w`` (see module docstring).

    Args:
        centre: Centre [m]; ``None``: put the start point (angle φ) at the position at reset.
        radius: Radius [m].
        u: First in-plane axis, unit, shape (3,).
        w: Second in-plane axis, unit, orthogonal to ``u``.
        angular_speed: ω [rad/s].
        phase: φ [rad].
        start_delay: Delay after reset [s].
        ramp_time: Speed ramp duration [s].
        max_speed: Speed limit of the correction motion [m/s].
    """

    def __init__(
        self,
        *,
        centre: FloatArray | None,
        radius: float,
        u: FloatArray,
        w: FloatArray,
        angular_speed: float,
        phase: float = 0.0,
        start_delay: float = 0.0,
        ramp_time: float = 0.0,
        max_speed: float = math.inf,
    ) -> None:
        super().__init__(3, max_speed=max_speed)
        self.radius = radius
        self.u = u.copy()
        self.w = w.copy()
        self._u = tuple(float(x) for x in self.u)
        self._w = tuple(float(x) for x in self.w)
        self.omega = angular_speed
        self.phase = phase
        self.start_delay = start_delay
        self.ramp_time = ramp_time
        self._fixed_centre = centre is not None
        self.centre = np.zeros(3) if centre is None else centre.copy()
        self._anchored = self._fixed_centre

    def reset(self, t: float, x: FloatArray) -> None:
        """Start the clock; place the centre if none was configured."""
        self.t0 = t
        if not self._fixed_centre:
            c, s = math.cos(self.phase), math.sin(self.phase)
            self.centre[:] = x - self.radius * (c * self.u + s * self.w)
        self._anchored = True
        self.update(t, x)

    def angle(self, t: float) -> tuple[float, float, float]:
        """``(θ, θ̇, θ̈)`` at time ``t`` [s] ([rad], [rad/s], [rad/s²])."""
        tau = t - self.t0 - self.start_delay
        om, T = self.omega, self.ramp_time
        if tau <= 0.0:
            return self.phase, 0.0, 0.0
        if T > 0.0 and tau < T:
            s = tau / T
            return (
                self.phase + om * T * (s**3 - 0.5 * s**4),
                om * (3.0 * s * s - 2.0 * s**3),
                om * (6.0 * s - 6.0 * s * s) / T,
            )
        return self.phase + om * (tau - 0.5 * T), om, 0.0

    def update(self, t: float, x: FloatArray) -> None:
        """Evaluate position, velocity and acceleration analytically."""
        if not self._anchored:
            self.reset(t, x)
            return
        th, dth, ddth = self.angle(t)
        c, s = math.cos(th), math.sin(th)
        r = self.radius
        # Float arithmetic on Python floats, one slice write per array (numpy scalar access
        # costs more than the arithmetic here).
        u0, u1, u2 = self._u
        w0, w1, w2 = self._w
        c0, c1, c2 = self.centre.tolist()
        a0, a1, a2 = c * u0 + s * w0, c * u1 + s * w1, c * u2 + s * w2  # radial
        t0, t1, t2 = c * w0 - s * u0, c * w1 - s * u1, c * w2 - s * u2  # tangent
        v, at, ar = r * dth, r * ddth, r * dth * dth
        self.x[:] = (c0 + r * a0, c1 + r * a1, c2 + r * a2)
        self.dx[:] = (v * t0, v * t1, v * t2)
        self.ddx[:] = (at * t0 - ar * a0, at * t1 - ar * a1, at * t2 - ar * a2)
