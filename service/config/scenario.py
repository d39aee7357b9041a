"""Scenario configuration: robot, simulated cell, controller stack, duration, evaluation."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from drivers.mujoco_fri.config import SimConfig
from service.config.base import (
    AngleList,
    StrictModel,
    load_yaml_model,
    read_yaml,
    resolve_file,
    set_dotted,
    validate_model,
)
from service.config.robot import RobotConfig, load_robot_config
from service.constraints.factory import ConstraintConfig
from service.errors import ConfigError
from service.solvers.factory import SolverConfig
from service.tasks.factory import TaskConfig


class ControllerConfig(StrictModel):
    """The controller: task stack (highest priority first), constraint stack and solver.

    Attributes:
        solver: Solver selection and options.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack (all of highest priority).
        velocity_filter_hz: Cut-off of the joint velocity estimator [Hz].
        use_external_torque: Pass the robot's external torque estimate to the solver.
        stop_damping: Damping rate of the fallback command after a solver failure [1/s]
            (``τ = -D M q̇``).
    """

    solver: SolverConfig
    tasks: list[TaskConfig] = Field(min_length=1)
    constraints: list[ConstraintConfig] = Field(default_factory=list)
    velocity_filter_hz: float = Field(default=math.inf, gt=0)
    use_external_torque: bool = True
    stop_damping: float = Field(default=5.0, ge=0)


class RandomInitial(StrictModel):
    """Draw the initial joint positions uniformly in ``[low, high]`` [rad] from the run's seed."""

    low: AngleList
    high: AngleList

    @model_validator(mode="after")
    def _ordered(self) -> RandomInitial:
        if len(self.low) != len(self.high):
            raise ValueError(f"high: expected {len(self.low)} values (as low), got {len(self.high)}")
        for i, (lo, hi) in enumerate(zip(self.low, self.high, strict=True)):
            if not lo <= hi:
                raise ValueError(f"joint {i}: low ({lo:.6g}) must be <= high ({hi:.6g})")
        return self


class InitialState(StrictModel):
    """Initial joint state.

    Attributes:
        q: Joint positions [rad] (or ``{deg: [...]}``); the nominal start.
        dq: Joint velocities [rad/s] (default zero).
        random: If given, ``q`` is drawn uniformly from this box with the scenario's seed.
    """

    q: AngleList
    dq: list[float] | None = None
    random: RandomInitial | None = None

    def draw(self, seed: int) -> list[float]:
        """The initial joint positions for a run with ``seed`` [rad]."""
        if self.random is None:
            return list(self.q)
        rng = np.random.default_rng(seed)
        return [float(v) for v in rng.uniform(self.random.low, self.random.high)]


class ScenarioConfig(StrictModel):
    """A scenario run by ``phri scenario run``.

    Attributes:
        name: Scenario name (report key ``scenario``).
        description: One line for people.
        robot: Path to the robot YAML (relative to the scenario file).
        duration: Simulated time [s] after commanding starts.
        mode: Timing mode (``inprocess`` now; ``lockstep``/``realtime`` across processes).
        initial: Initial joint state.
        sim: The simulated robot (MuJoCo with FRI semantics).
        controller: The control stack.
        seed: Random seed (noise, random initial states).
        record_every: Keep every N-th cycle in the time series (1 = all).
    """

    name: str = Field(min_length=1)
    description: str = ""
    robot: Path
    duration: float = Field(gt=0)
    mode: Literal["inprocess", "lockstep", "realtime"] = "inprocess"
    initial: InitialState
    sim: SimConfig = Field(default_factory=SimConfig)
    controller: ControllerConfig
    seed: int = 0
    record_every: int = Field(default=1, ge=1)

    @field_validator("robot", mode="before")
    @classmethod
    def _resolve(cls, value: Any, info: ValidationInfo) -> Any:
        return resolve_file(value, info, "robot file")

    @model_validator(mode="after")
    def _initial_size(self) -> ScenarioConfig:
        if self.initial.random is not None and len(self.initial.random.low) != len(self.initial.q):
            raise ValueError(
                f"initial.random.low: expected {len(self.initial.q)} values (as initial.q), "
                f"got {len(self.initial.random.low)}"
            )
        if self.initial.dq is not None and len(self.initial.dq) != len(self.initial.q):
            raise ValueError(
                f"initial.dq: expected {len(self.initial.q)} values (as initial.q), "
                f"got {len(self.initial.dq)}"
            )
        return self


def load_scenario(
    path: Path | str, overrides: dict[str, Any] | None = None
) -> tuple[ScenarioConfig, RobotConfig]:
    """Load a scenario and its robot, cross-checking sizes.

    Args:
        path: The scenario YAML.
        overrides: Dotted keys (``controller.tasks[0].stiffness``) to set before validation.

    Raises:
        ConfigError: Naming the file, the key and the reason.
    """
    path = Path(path)
    if overrides:
        data = read_yaml(path)
        for key, value in overrides.items():
            set_dotted(data, key, value, where=str(path))
        cfg = validate_model(path, data, ScenarioConfig)
    else:
        cfg = load_yaml_model(path, ScenarioConfig)
    robot = load_robot_config(cfg.robot)
    if len(cfg.initial.q) != robot.dof:
        raise ConfigError(
            f"{path}: initial.q: expected {robot.dof} values (joints of {robot.name}), "
            f"got {len(cfg.initial.q)}"
        )
    if cfg.initial.random is not None:
        boxes = zip(robot.limits.position_min, robot.limits.position_max,
                    cfg.initial.random.low, cfg.initial.random.high, strict=True)
        for i, (lo, hi, rlo, rhi) in enumerate(boxes):
            if rlo < lo or rhi > hi:
                raise ConfigError(
                    f"{path}: initial.random: joint {i} box [{rlo:.6g}, {rhi:.6g}] leaves the hardware "
                    f"range [{lo:.6g}, {hi:.6g}]"
                )
    for i, (q, lo, hi) in enumerate(
        zip(cfg.initial.q, robot.limits.position_min, robot.limits.position_max, strict=True)
    ):
        if not lo <= q <= hi:
            raise ConfigError(
                f"{path}: initial.q[{i}]: {q:.6g} rad outside the hardware range [{lo:.6g}, {hi:.6g}]"
            )
    return cfg, robot
