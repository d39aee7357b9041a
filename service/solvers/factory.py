"""Build a solver from configuration.

`SolverConfig` is the discriminated union (on ``kind``) of every solver's config model; a
scenario's ``controller.solver`` mapping is one of them, e.g.::

    solver:
      kind: augmented
      singularity: {sigma_min: 0.01, sigma_max: 0.04}
      saturation: {conflict_tolerance: 1.0e-4, stop_deceleration: 5.0}
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated

from pydantic import Field

from service.constraints.base import Constraint
from service.solvers.augmented import AugmentedConfig, AugmentedProjectorSolver
from service.solvers.base import Solver
from service.solvers.dcts import DCTSConfig, DCTSSolver
from service.solvers.firas import FirasConfig, FirasSolver
from service.solvers.ghc import GHCConfig, GHCSolver
from service.solvers.qp_strict import StrictQPConfig, StrictQPSolver
from service.solvers.qp_weighted import WeightedQPConfig, WeightedQPSolver
from service.solvers.successive import SuccessiveConfig, SuccessiveProjectorSolver
from service.tasks.base import Task

SolverConfig = Annotated[
    SuccessiveConfig
    | AugmentedConfig
    | FirasConfig
    | WeightedQPConfig
    | StrictQPConfig
    | GHCConfig
    | DCTSConfig,
    Field(discriminator="kind"),
]
"""Any solver configuration, selected by its ``kind`` key."""


def build_solver(
    cfg: SolverConfig, nv: int, tasks: Sequence[Task], constraints: Sequence[Constraint]
) -> Solver:
    """Create the solver for a task stack (highest priority first) and a constraint stack.

    The projector solvers run the SJS saturation loop whenever ``constraints`` is not empty.

    Args:
        cfg: The solver configuration.
        nv: Number of joints.
        tasks: Task stack.
        constraints: Constraint stack.

    Returns:
        The solver.
    """
    if isinstance(cfg, SuccessiveConfig):
        return SuccessiveProjectorSolver(nv, tasks, constraints, config=cfg)
    if isinstance(cfg, AugmentedConfig):
        return AugmentedProjectorSolver(nv, tasks, constraints, config=cfg)
    if isinstance(cfg, WeightedQPConfig):
        return WeightedQPSolver(nv, tasks, constraints, config=cfg)
    if isinstance(cfg, StrictQPConfig):
        return StrictQPSolver(nv, tasks, constraints, config=cfg)
    if isinstance(cfg, GHCConfig):
        return GHCSolver(nv, tasks, constraints, config=cfg)
    if isinstance(cfg, DCTSConfig):
        return DCTSSolver(nv, tasks, constraints, config=cfg)
    return FirasSolver(nv, tasks, constraints, config=cfg)
