"""Solvers: turn a task stack and a constraint stack into joint torques, one module each."""

from service.solvers.base import Solver, SolverDiagnostics, SolverResult

__all__ = ["Solver", "SolverDiagnostics", "SolverResult"]
