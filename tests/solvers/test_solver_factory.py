"""`build_solver` and the `SolverConfig` union."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError
from solver_doubles import FrameTask, JointDamping, JointLimitBox

from service.model.robot_model import RobotModel
from service.solvers import (
    AugmentedConfig,
    AugmentedProjectorSolver,
    FirasSolver,
    SolverConfig,
    SuccessiveProjectorSolver,
    build_solver,
)
from service.solvers.base import Solver
from service.tasks.base import Task

ADAPTER: TypeAdapter[SolverConfig] = TypeAdapter(SolverConfig)


def tasks() -> list[Task]:
    return [FrameTask("tcp", "tcp", [0, 1, 2], 7), JointDamping(7)]


@pytest.mark.parametrize(
    ("data", "cls"),
    [
        ({"kind": "augmented"}, AugmentedProjectorSolver),
        (
            {"kind": "successive", "singularity": {"sigma_min": 0.001, "sigma_max": 0.01}},
            SuccessiveProjectorSolver,
        ),
        (
            {
                "kind": "firas",
                "position_min": {"deg": [-170] * 7},
                "position_max": {"deg": [170] * 7},
                "critical_distance": {"deg": 10},
                "eta": 0.1,
                "hierarchy": {"kind": "successive"},
            },
            FirasSolver,
        ),
    ],
)
def test_build_each_kind(model: RobotModel, data: dict[str, Any], cls: type[Solver]) -> None:
    cfg = ADAPTER.validate_python(data)
    limits = JointLimitBox(model.q_min, model.q_max, model.dq_max, np.full(7, 10.0))
    solver = build_solver(cfg, 7, tasks(), [limits])
    assert isinstance(solver, cls)
    snap = model.update(np.array([0.1, 0.5, 0.0, -1.0, 0.0, 0.7, 0.0]), np.zeros(7))
    res = solver.solve(snap, 0.0, 1e-3, np.zeros(7))
    assert np.all(np.isfinite(res.tau))
    assert res.diag.active.shape == (7,)
    if isinstance(solver, FirasSolver):
        assert isinstance(solver.inner, SuccessiveProjectorSolver)
        assert solver.inner.sjs is not None


def test_options_reach_the_solver(model: RobotModel) -> None:
    cfg = ADAPTER.validate_python(
        {
            "kind": "augmented",
            "task_singularity": {"damping": {"sigma_min": 0.1, "sigma_max": 1.0}},
            "saturation": {"max_iterations": 3, "stop_deceleration": 2.0, "latch_stop": False},
        }
    )
    assert isinstance(cfg, AugmentedConfig)
    solver = build_solver(cfg, 7, tasks(), [])
    assert isinstance(solver, AugmentedProjectorSolver)
    assert solver.sjs is None  # no constraints: no saturation loop
    assert solver.levels[1].inv.sigma_min == 0.1
    assert solver.levels[0].inv.sigma_min == cfg.singularity.sigma_min
    limits = JointLimitBox(model.q_min, model.q_max, model.dq_max, np.full(7, 10.0))
    solver = build_solver(cfg, 7, tasks(), [limits])
    assert isinstance(solver, AugmentedProjectorSolver)
    assert solver.sjs is not None and solver.sjs.max_iterations == 3
    assert solver.sjs.config.stop_deceleration == 2.0


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"kind": "augmented", "sigma": 1.0}, "Extra inputs"),
        ({"kind": "qp"}, "does not match any of the expected tags"),
        (
            {"kind": "augmented", "singularity": {"sigma_min": 0.1, "sigma_max": 0.01}},
            "sigma_min < sigma_max",
        ),
        ({"kind": "successive", "saturation": {"conflict_tolerance": 2.0}}, "less than 1"),
        (
            {
                "kind": "firas",
                "position_min": [0] * 7,
                "position_max": [1] * 7,
                "critical_distance": 0.1,
                "eta": 0.1,
                "variable_gain": True,
            },
            "damping_distance",
        ),
        ({"kind": "qp_weighted", "weights": [1.0, -0.5]}, "every weight must be finite and > 0"),
        ({"kind": "ghc", "weights": [1.0, float("nan")]}, "every weight must be finite and > 0"),
    ],
)
def test_bad_configs_are_rejected(data: dict[str, Any], match: str) -> None:
    with pytest.raises(ValidationError, match=match):
        ADAPTER.validate_python(data)


def test_joint_tasks_get_the_joint_thresholds() -> None:
    cfg = ADAPTER.validate_python(
        {"kind": "successive", "joint_singularity": {"sigma_min": 0.03, "sigma_max": 0.3}}
    )
    solver = build_solver(cfg, 7, tasks(), [])
    assert isinstance(solver, SuccessiveProjectorSolver)
    assert (solver.levels[0].inv.sigma_min, solver.levels[1].inv.sigma_min) == (0.005, 0.03)
