"""Build a `Controller` from configuration."""

from __future__ import annotations

from service.config.robot import RobotConfig
from service.config.scenario import ControllerConfig
from service.constraints.factory import build_constraint
from service.control.controller import Controller
from service.model.robot_model import RobotModel
from service.solvers.factory import build_solver
from service.tasks.factory import build_task


def build_controller(cfg: ControllerConfig, robot: RobotConfig, dt: float) -> Controller:
    """Create the model, the task and constraint stacks and the solver; wrap them.

    Args:
        cfg: Controller configuration.
        robot: Robot configuration.
        dt: Control period [s].
    """
    model = RobotModel(robot)
    tasks = [build_task(t, model) for t in cfg.tasks]
    constraints = [build_constraint(c, model) for c in cfg.constraints]
    solver = build_solver(cfg.solver, model.nv, tasks, constraints)
    return Controller(
        model,
        tasks,
        constraints,
        solver,
        dt=dt,
        velocity_cutoff_hz=cfg.velocity_filter_hz,
        stop_damping=cfg.stop_damping,
    )
