"""Robot description configuration: URDF path, named frames, hardware limits."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, ValidationInfo, field_validator, model_validator

from service.config.base import AngleList, StrictModel, load_yaml_model, resolve_file
from service.errors import ConfigError


class JointLimits(StrictModel):
    """Per-joint limits, SI units; YAML may give angles as ``{deg: [...]}``.

    Attributes:
        position_min: Lower position limits [rad], shape (n,).
        position_max: Upper position limits [rad], shape (n,).
        velocity_max: Velocity limits [rad/s], shape (n,), symmetric.
        torque_max: Torque limits [Nm], shape (n,), symmetric.
        acceleration_max: Acceleration limits [rad/s²], shape (n,), symmetric; optional.
    """

    position_min: AngleList
    position_max: AngleList
    velocity_max: AngleList
    torque_max: list[float]
    acceleration_max: AngleList | None = None

    @model_validator(mode="after")
    def _consistent(self) -> JointLimits:
        n = len(self.position_min)
        for key in ("position_max", "velocity_max", "torque_max", "acceleration_max"):
            value = getattr(self, key)
            if value is not None and len(value) != n:
                raise ValueError(f"{key}: expected {n} values (as position_min), got {len(value)}")
        for i, (lo, hi) in enumerate(zip(self.position_min, self.position_max, strict=True)):
            if not lo < hi:
                raise ValueError(f"joint {i}: position_min ({lo:.6g}) must be < position_max ({hi:.6g})")
        for key in ("velocity_max", "torque_max", "acceleration_max"):
            value = getattr(self, key)
            if value is not None and any(not v > 0 for v in value):
                raise ValueError(f"{key}: every value must be > 0, got {value}")
        return self


class RobotConfig(StrictModel):
    """A robot: its URDF, the frames the project names, and its hardware limits.

    Attributes:
        name: Short robot name.
        urdf: Path to the URDF (relative paths resolve against the YAML file's folder).
        joints: Names of the actuated joints in order; default: every movable joint of the URDF.
        frames: Role -> URDF frame name; ``flange`` and ``tcp`` are required.
        limits: Hardware limits.
    """

    name: str = Field(min_length=1)
    urdf: Path
    joints: list[str] | None = None
    frames: dict[str, str]
    limits: JointLimits

    @field_validator("urdf", mode="before")
    @classmethod
    def _resolve_urdf(cls, value: Any, info: ValidationInfo) -> Any:
        return resolve_file(value, info, "URDF file")

    @field_validator("frames")
    @classmethod
    def _required_frames(cls, value: dict[str, str]) -> dict[str, str]:
        missing = {"flange", "tcp"} - set(value)
        if missing:
            raise ValueError(f"missing frame roles {sorted(missing)}")
        return value

    @property
    def dof(self) -> int:
        """Number of actuated joints."""
        return len(self.limits.position_min)


def load_robot_config(path: Path | str) -> RobotConfig:
    """Load a robot YAML and check it against its URDF (joint count, joint and frame names).

    Raises:
        ConfigError: Naming the file, the key and the reason.
    """
    from service.model.robot_model import urdf_summary  # local: keeps config import light

    cfg = load_yaml_model(path, RobotConfig)
    summary = urdf_summary(cfg.urdf)
    names = cfg.joints if cfg.joints is not None else summary.joint_names
    unknown = [j for j in names if j not in summary.joint_names]
    if unknown:
        raise ConfigError(f"{path}: joints: not in {cfg.urdf.name}: {unknown}")
    if len(names) != cfg.dof:
        raise ConfigError(
            f"{path}: limits.position_min: expected {len(names)} values (actuated joints of "
            f"{cfg.urdf.name}), got {cfg.dof}"
        )
    for role, frame in cfg.frames.items():
        if frame not in summary.frame_names:
            raise ConfigError(f"{path}: frames.{role}: frame {frame!r} not in {cfg.urdf.name}")
    return cfg
