"""Configuration of the simulated robot: physics, robot-side control, FRI session, sensors, pushes.

`SimConfig` is independent of the robot: per-joint values may be one number (every joint) or one
value per joint, and their count is checked against the robot when one is known (``dof`` of
`load_sim_config` / `parse_sim_config`, and `check_joint_counts` called by `MujocoFriRobot`).
Every failure is a `ConfigError` naming the key and the reason. Angular quantities (positions, velocities,
accelerations) may be written ``{deg: ...}`` in YAML.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, ValidationError, ValidationInfo, field_validator
from pydantic_core import PydanticCustomError

from service.config.base import Angle, AngleList, StrictModel, format_validation_error, load_yaml_model
from service.errors import ConfigError

FloatArray = NDArray[np.float64]

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
"""A finite number."""

JointValues = FiniteFloat | list[FiniteFloat]
"""One value for every joint, or one value per joint."""

JointAngles = Angle | AngleList
"""Like `JointValues` for angular quantities: YAML may write ``{deg: ...}``."""

Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
"""Three finite numbers (x, y, z)."""


def invalid(reason: str) -> PydanticCustomError:
    """A validation error whose message is exactly ``reason`` (no "Value error," prefix)."""
    return PydanticCustomError("invalid", "{reason}", {"reason": reason})


def _values(v: float | list[float]) -> list[float]:
    return [float(v)] if isinstance(v, float | int) else [float(x) for x in v]


def check_nonnegative(v: Any) -> Any:
    """Every value finite and >= 0."""
    if not all(math.isfinite(x) and x >= 0 for x in _values(v)):
        raise invalid(f"every value must be finite and >= 0, got {v}")
    return v


def check_positive(v: Any) -> Any:
    """Every value finite and > 0."""
    if not all(math.isfinite(x) and x > 0 for x in _values(v)):
        raise invalid(f"every value must be finite and > 0, got {v}")
    return v


def joint_vector(values: JointValues, n: int, key: str) -> FloatArray:
    """Expand a per-joint setting to a vector.

    Args:
        values: A scalar (every joint) or ``n`` values.
        n: Number of joints.
        key: Dotted key for the error message.

    Returns:
        The values, shape (n,).

    Raises:
        ConfigError: If a list has the wrong length.
    """
    if isinstance(values, float | int):
        return np.full(n, float(values))
    if len(values) != n:
        raise ConfigError(f"sim: {key}: expected {n} values (one per joint), got {len(values)}")
    return np.array(values, dtype=float)


class JointImpedanceConfig(StrictModel):
    """The robot's joint impedance in TORQUE mode, acting around the commanded position.

    ``stiffness = damping = 0`` gives pure torque control.

    Attributes:
        stiffness: Joint stiffness K [Nm/rad], scalar or per joint, >= 0.
        damping: Joint damping D [Nm·s/rad], scalar or per joint, >= 0.
    """

    stiffness: JointValues = 0.0
    damping: JointValues = 0.0

    _nonnegative = field_validator("stiffness", "damping")(check_nonnegative)


class HoldConfig(StrictModel):
    """The robot's own position controller, used whenever no client commands it.

    Attributes:
        stiffness: Position gain [Nm/rad], scalar or per joint, > 0.
        damping: Velocity gain [Nm·s/rad], scalar or per joint, >= 0.
    """

    stiffness: JointValues = 1000.0
    damping: JointValues = 40.0

    _positive = field_validator("stiffness")(check_positive)
    _nonnegative = field_validator("damping")(check_nonnegative)


class PayloadConfig(StrictModel):
    """A rigid payload the robot does NOT compensate (unknown to its gravity model).

    Attributes:
        body: Body (URDF link or frame role) it is fixed to.
        mass: Mass [kg], > 0.
        com: Centre of mass in the body frame [m].
        inertia: Inertia about the CoM in body axes [kg·m²]: ``[ixx, iyy, izz]`` or
            ``[ixx, iyy, izz, ixy, ixz, iyz]``.
    """

    body: str = "flange"
    mass: float = Field(gt=0, allow_inf_nan=False)
    com: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    inertia: list[FiniteFloat] = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    @field_validator("inertia")
    @classmethod
    def _inertia(cls, v: list[float]) -> list[float]:
        if len(v) not in (3, 6):
            raise invalid(f"expected 3 (diagonal) or 6 values, got {len(v)}")
        if any(x < 0 for x in v[:3]):
            raise invalid(f"diagonal must be >= 0, got {v[:3]}")
        return v


class MismatchConfig(StrictModel):
    """How the simulated robot differs from the controller's URDF model.

    Attributes:
        mass_scale: Factor on link masses: one number for every link, or ``{link: factor}``.
        inertia_scale: Factor on link rotational inertias, same forms.
    """

    mass_scale: float | dict[str, float] = 1.0
    inertia_scale: float | dict[str, float] = 1.0

    @field_validator("mass_scale", "inertia_scale")
    @classmethod
    def _positive(cls, v: float | dict[str, float]) -> float | dict[str, float]:
        items = v.items() if isinstance(v, dict) else [("", v)]
        for link, scale in items:
            if not (math.isfinite(scale) and scale > 0):
                where = f" of {link}" if link else ""
                raise invalid(f"scale{where} must be finite and > 0, got {scale}")
        return v

    def scale_of(self, key: Literal["mass_scale", "inertia_scale"], link: str) -> float:
        """The factor for ``link`` (1 when a per-link mapping does not name it)."""
        v = getattr(self, key)
        if isinstance(v, dict):
            return float(v.get(link, 1.0))
        return float(v)


class NoiseConfig(StrictModel):
    """Sensor noise (Gaussian, then quantisation) of the measured values.

    Attributes:
        position_std: Standard deviation of the measured position [rad].
        position_quantum: Encoder resolution [rad] (0: none).
        torque_std: Standard deviation of the measured torque [Nm].
        torque_quantum: Torque sensor resolution [Nm] (0: none).
    """

    position_std: Angle = Field(default=0.0, ge=0, allow_inf_nan=False)
    position_quantum: Angle = Field(default=0.0, ge=0, allow_inf_nan=False)
    torque_std: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    torque_quantum: float = Field(default=0.0, ge=0, allow_inf_nan=False)


class QualityConfig(StrictModel):
    """FRI session and connection quality grading.

    Each cycle is graded OK, LATE, INVALID or MISSED. The bad fraction over the sliding window
    (LATE weighted by ``late_weight``, INVALID and MISSED by 1) gives the quality: EXCELLENT up to
    ``excellent_max``, GOOD up to ``good_max``, FAIR up to ``fair_max``, else POOR. The window
    starts full of MISSED cycles when the client connects, so quality builds up.

    Attributes:
        window: Sliding window length [cycles].
        excellent_max: Largest bad fraction graded EXCELLENT.
        good_max: Largest bad fraction graded GOOD.
        fair_max: Largest bad fraction graded FAIR.
        late_fraction: A reply is late when its declared latency exceeds this fraction of the
            send period.
        late_weight: Weight of a late cycle in the bad fraction.
        ready_cycles: Consecutive cycles at GOOD or better before MONITORING_READY.
        wait_cycles: Consecutive valid, in-tolerance replies in COMMANDING_WAIT before
            COMMANDING_ACTIVE.
        wait_tolerance: Largest |q_cmd - q_measured| [rad] accepted in COMMANDING_WAIT.
        idle_timeout: Without any reply for this long [s], the session falls back to IDLE.
    """

    window: int = Field(default=100, ge=1)
    excellent_max: float = Field(default=0.01, ge=0, le=1)
    good_max: float = Field(default=0.05, ge=0, le=1)
    fair_max: float = Field(default=0.2, ge=0, le=1)
    late_fraction: float = Field(default=0.5, gt=0, allow_inf_nan=False)
    late_weight: float = Field(default=1.0, ge=0, le=1)
    ready_cycles: int = Field(default=10, ge=1)
    wait_cycles: int = Field(default=1, ge=1)
    wait_tolerance: Angle = Field(default=0.01, gt=0, allow_inf_nan=False)
    idle_timeout: float = Field(default=0.1, gt=0, allow_inf_nan=False)

    @field_validator("good_max", "fair_max")
    @classmethod
    def _ordered(cls, v: float, info: ValidationInfo) -> float:
        below = "excellent_max" if info.field_name == "good_max" else "good_max"
        lower = info.data.get(below)
        if lower is not None and v < lower:
            raise invalid(f"must be >= {below} ({lower}), got {v}")
        return v


class BrakeConfig(StrictModel):
    """Safety stops STOP1/STOP2: braking along a bounded deceleration, then hold.

    Attributes:
        deceleration: Braking deceleration per joint [rad/s²], scalar or per joint, > 0. A
            joint that could not stop before its position limit at this rate brakes harder.
        limit_margin: The braking reference stops this far inside the position limits [rad].
        settle_time: After the braking reference has stopped, the brakes engage (STOP1) or the
            drives hold (STOP2) at standstill or at the latest after this time [s].
        standstill_velocity: Speed below which a joint counts as stopped [rad/s].
    """

    deceleration: JointAngles = 5.0
    limit_margin: Angle = Field(default=0.02, ge=0, allow_inf_nan=False)
    settle_time: float = Field(default=0.05, ge=0, allow_inf_nan=False)
    standstill_velocity: Angle = Field(default=1e-3, gt=0, allow_inf_nan=False)

    _positive = field_validator("deceleration")(check_positive)


class DivergenceConfig(StrictModel):
    """Bounds beyond which the simulation counts as diverged.

    Attributes:
        max_velocity: Largest sane joint speed [rad/s].
        max_position: Largest sane |joint position| [rad].
    """

    max_velocity: Angle = Field(default=100.0, gt=0, allow_inf_nan=False)
    max_position: Angle = Field(default=20.0, gt=0, allow_inf_nan=False)


class SpringConfig(StrictModel):
    """A hand that holds a point: a stiff spring-damper from the point to an anchor.

    Adds ``F = k (a - p) - d ṗ`` [N] (world axes) to the wrench's constant force, scaled by the
    same trapezoid, where ``p`` and ``ṗ`` are the point's position and velocity.

    Attributes:
        stiffness: ``k`` [N/m].
        damping: ``d`` [N·s/m].
        anchor: ``a`` [m], world; ``null``: where the point is when the wrench becomes active
            (the robot is held where it is).
    """

    stiffness: float = Field(gt=0, allow_inf_nan=False)
    damping: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    anchor: Vec3 | None = None


class WrenchConfig(StrictModel):
    """A scripted external wrench (a person's push, a tool reaction).

    The wrench acts at a point fixed in a body; force and torque are given in world axes and
    scaled by a trapezoid: 0 before ``t0``, a linear ramp of ``ramp`` seconds up, full, a ramp down
    ending at ``t1``, 0 after.

    Attributes:
        name: Label used in ground truth and events (default: ``wrench<i>``).
        body: Body name (URDF link, or frame role such as ``flange``).
        point: Point of application in the body frame [m].
        force: Force in world axes [N].
        torque: Pure torque in world axes [Nm].
        t0: Start [s].
        t1: End [s]; ``null``: never ends.
        ramp: Ramp time [s] at each end.
        spring: A spring-damper to an anchor added to ``force`` (a holding hand), or none.
    """

    name: str | None = None
    body: str = Field(min_length=1)
    point: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    force: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    torque: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    t0: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    t1: float | None = None
    ramp: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    spring: SpringConfig | None = None

    @field_validator("t1")
    @classmethod
    def _after_t0(cls, v: float | None, info: ValidationInfo) -> float | None:
        t0 = info.data.get("t0")
        if v is not None and t0 is not None and not (math.isfinite(v) and v > t0):
            raise invalid(f"must be finite and > t0 ({t0}), got {v}")
        return v

    @field_validator("ramp")
    @classmethod
    def _fits(cls, v: float, info: ValidationInfo) -> float:
        t0, t1 = info.data.get("t0"), info.data.get("t1")
        if t0 is not None and t1 is not None and 2.0 * v > t1 - t0:
            raise invalid(f"two ramps ({2 * v} s) exceed the window t1 - t0 = {t1 - t0} s")
        return v


_PER_JOINT_KEYS: tuple[tuple[str, ...], ...] = (
    ("joint_impedance", "stiffness"),
    ("joint_impedance", "damping"),
    ("hold", "stiffness"),
    ("hold", "damping"),
    ("friction",),
    ("damping",),
    ("brake", "deceleration"),
)


class SimConfig(StrictModel):
    """The simulated LBR: MuJoCo physics with FRI semantics.

    Attributes:
        control_period: FRI send period [s]; an integer multiple of ``physics_dt``.
        physics_dt: MuJoCo time step [s].
        integrator: MuJoCo integrator (``implicitfast`` treats the drives' damping implicitly).
        joint_impedance: Robot-side joint impedance in TORQUE mode.
        hold: The robot's own position controller when not commanded.
        payload: An uncompensated payload, or none.
        mismatch: Mass/inertia differences from the controller's URDF.
        friction: Dry joint friction (MuJoCo ``frictionloss``) [Nm], scalar or per joint.
        damping: Viscous joint damping [Nm·s/rad], scalar or per joint.
        noise: Sensor noise and quantisation.
        ext_torque_filter_hz: First-order low-pass cut-off of the external torque estimate [Hz]
            (0: unfiltered).
        quality: Session and connection-quality grading.
        position_guard: Largest |q_cmd - q_measured| [rad] while commanding; beyond: STOP1.
        brake: Safety stop braking.
        divergence: Sanity bounds of the physics state.
        operation_mode: Reported operation mode.
        wrenches: Scripted external wrenches.
        seed: Random seed of the sensor noise (combined with the robot's ``seed`` argument).
    """

    physics_dt: float = Field(default=0.0005, gt=0, allow_inf_nan=False)
    control_period: float = Field(default=0.001, gt=0, allow_inf_nan=False)
    integrator: Literal["euler", "implicit", "implicitfast"] = "implicitfast"
    joint_impedance: JointImpedanceConfig = Field(default_factory=JointImpedanceConfig)
    hold: HoldConfig = Field(default_factory=HoldConfig)
    payload: PayloadConfig | None = None
    mismatch: MismatchConfig = Field(default_factory=MismatchConfig)
    friction: JointValues = 0.0
    damping: JointValues = 0.0
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    ext_torque_filter_hz: float = Field(default=20.0, ge=0, allow_inf_nan=False)
    quality: QualityConfig = Field(default_factory=QualityConfig)
    position_guard: Angle = Field(default=0.05, gt=0, allow_inf_nan=False)
    brake: BrakeConfig = Field(default_factory=BrakeConfig)
    divergence: DivergenceConfig = Field(default_factory=DivergenceConfig)
    operation_mode: Literal["T1", "T2", "AUT"] = "AUT"
    wrenches: list[WrenchConfig] = Field(default_factory=list)
    seed: int = 0

    _nonnegative = field_validator("friction", "damping")(check_nonnegative)

    @field_validator("control_period")
    @classmethod
    def _multiple(cls, v: float, info: ValidationInfo) -> float:
        h = info.data.get("physics_dt")
        if h is not None:
            ratio = v / h
            if not math.isfinite(ratio) or ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
                raise invalid(f"{v} s is not an integer multiple of physics_dt ({h} s)")
        return v

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period / self.physics_dt)

    def joint_count_problem(self, n: int) -> str | None:
        """Describe the first per-joint setting whose length is not ``n``, or return None."""
        for path in _PER_JOINT_KEYS:
            value: Any = self
            for part in path:
                value = getattr(value, part)
            if isinstance(value, list) and len(value) != n:
                return f"{'.'.join(path)}: expected {n} values (one per joint), got {len(value)}"
        return None

    def check_joint_counts(self, n: int) -> None:
        """Raise `ConfigError` if a per-joint setting does not have ``n`` values."""
        problem = self.joint_count_problem(n)
        if problem is not None:
            raise ConfigError(f"sim: {problem}")


def parse_sim_config(data: dict[str, Any], *, dof: int | None = None, source: str = "sim") -> SimConfig:
    """Validate a mapping into a `SimConfig`.

    Args:
        data: The mapping (e.g. a YAML section).
        dof: Number of robot joints, to check per-joint lists; None: not checked here.
        source: Name used as the file part of error messages.

    Raises:
        ConfigError: ``source: key: reason``.
    """
    try:
        cfg = SimConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc)) from exc
    _check_dof(cfg, dof, source)
    return cfg


def _check_dof(cfg: SimConfig, dof: int | None, source: str) -> None:
    if dof is not None:
        problem = cfg.joint_count_problem(dof)
        if problem is not None:
            raise ConfigError(f"{source}: {problem}")


def load_sim_config(path: Path | str, *, dof: int | None = None) -> SimConfig:
    """Load a sim YAML file.

    Raises:
        ConfigError: ``file: key: reason``.
    """
    cfg = load_yaml_model(path, SimConfig)
    _check_dof(cfg, dof, str(path))
    return cfg
