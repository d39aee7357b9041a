"""Solvers: turn a task stack and a constraint stack into joint torques, one module each."""

from service.solvers.augmented import AugmentedConfig, AugmentedProjectorSolver
from service.solvers.base import Solver, SolverDiagnostics, SolverResult
from service.solvers.factory import SolverConfig, build_solver
from service.solvers.firas import FirasConfig, FirasSolver
from service.solvers.successive import SuccessiveConfig, SuccessiveProjectorSolver

__all__ = [
    "AugmentedConfig",
    "AugmentedProjectorSolver",
    "FirasConfig",
    "FirasSolver",
    "Solver",
    "SolverConfig",
    "SolverDiagnostics",
    "SolverResult",
    "SuccessiveConfig",
    "SuccessiveProjectorSolver",
    "build_solver",
]
