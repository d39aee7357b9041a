"""Shared building blocks of the QP solvers (thesis ch. 2.3-2.4, 4.3, 6).

Every QP solver of the project (`qp_weighted`, `qp_strict`, `ghc`, `dcts`) works in the same
decision variable, the *command acceleration*

    q̈_τ = M⁻¹ (τ - ν - g),        so that   M q̈_τ + ν + g = τ              (eq. 2.39b, 4.13b)

is the dynamics constraint solved in closed form (the torque is not a separate variable). The
model's dynamics ``M q̈ + ν + g = τ + τ_ext`` then give the acceleration the robot really takes,
``q̈ = q̈_τ + M⁻¹ τ_ext``. In this variable the rows of eq. 4.13 read

    τ_min - ν - g  <=  M q̈_τ  <=  τ_max - ν - g                              (eq. 4.13c)
    c̈_min - J̇_c q̇ - J_c M⁻¹ τ_ext  <=  J_c q̈_τ  <=  c̈_max - J̇_c q̇ - J_c M⁻¹ τ_ext  (eq. 4.13d)

i.e. the printed eq. 4.13d/6.4d with its ``q̈`` read as ``q̈_τ``. A task ``i`` asks for
``J_i q̈_τ = r_i`` with the target

    r_i = ẍ_i - J̇_i q̇ - δ_i,   δ_i = J_i M⁻¹ τ_ext  (``external_torque_in_tasks``)  or 0.

With δ_i = 0 (default, as the project's projector solvers) the human's push adds its natural
effect ``J_i M⁻¹ τ_ext`` on top of the commanded task acceleration (OSC of eq. 2.12 with
``f_ext = 0``). With δ_i = J_i M⁻¹ τ_ext the task equation holds for the real acceleration
(eq. 2.41a-2.43a, 4.13a, 6.4e as printed): the push is compensated in the task space and yields
only in the null space. Joint-space tasks (``dim == nv``) never compensate τ_ext: that would
cancel every push (App. A.3).

This module provides the persistent ProxSuite wrapper (`DenseQP`), the stacking of the task and
constraint rows into ``q̈_τ`` (`TaskBlock`, `ConstraintBlock`), the augmented dynamically
consistent projectors (`AugmentedProjectors`) and the common solver skeleton (`QPSolverBase`),
which repairs constraint boxes that cannot all hold at once (`service.solvers.qp_repair`).
"""

from __future__ import annotations

import math
import time
from abc import abstractmethod
from collections.abc import Callable, Sequence
from typing import Annotated, Literal

import numpy as np
from proxsuite import proxqp
from pydantic import AfterValidator, Field, field_validator

from service.config.base import StrictModel
from service.constraints.base import Constraint
from service.constraints.stack import ConstraintStack
from service.errors import ConfigError, ShapeError, SolverError, check_shape
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers import _lapack as lapack
from service.solvers.base import Solver, SolverResult
from service.solvers.projector import psd_damping
from service.solvers.singular import SingularityConfig, SmoothInverse
from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.impedance import double_diagonalization_damping

# ---------------------------------------------------------------------------------- configs


class ProxQPSettings(StrictModel):
    """Options of the ProxSuite dense solver.

    Attributes:
        eps_abs: Absolute tolerance of the primal and dual residuals.
        eps_rel: Relative tolerance (0: absolute only).
        max_iter: Outer iteration limit of one solve; reaching it is a `SolverError`. With
            ``max_iter_in`` it bounds the time of a failing cycle (about 4-5 µs per iteration for
            the project's problem sizes; a warm-started cycle typically needs 2-30).
        max_iter_in: Inner iteration limit per outer iteration (ProxSuite's default, 1500, let
            one cycle of the strict hierarchy run 1503 iterations, 25 ms).
        eps_infeasible: Tolerance of ProxSuite's primal and dual infeasibility certificates. Its
            default (1e-4) reported feasible DCTS problems with large multipliers infeasible; an
            infeasible problem that is not certified ends at ``max_iter``.
        recheck_infeasible: Do not take ProxSuite's "primal infeasible" verdict as final: solve
            such a problem once more from a cold start with the certificate test off, and call it
            infeasible only when that solve fails too (at ``max_iter``). ProxSuite 0.8.0's dense
            test evaluates the bound term of the certificate as ``uᵀ[dz]₊ - lᵀ min(dz, 0)``
            instead of ``uᵀ[dz]₊ + lᵀ min(dz, 0)`` (it certifies the box ``[-l, u]``): a
            multiplier step that moves weight between two rows that are dependent modulo the
            equalities (``Aᵀdy + Cᵀdz = 0`` exactly) and lowers a row with an infinite (or
            negative) lower bound passes as a certificate of a feasible problem
            (``docs/dcts.md`` §11).
        accept_primal: A solve whose last attempt (after the cold retry and the recheck) ends at
            ``max_iter`` with its primal residual (the largest bound violation, e.g. [rad/s²]) at
            most this and its dual residual at most
            ``accept_dual`` counts as solved (`DenseQP.inexact`); 0: never. Omitted: 1e-6 for
            the problems whose failure has no finer fallback (``last_resort``: the weighted QP,
            GHC, the strict hierarchy's first level, DCTS's relaxed problem, the repair of
            conflicting boxes), never for the others (DCTS's exact problem first folds
            dependent rows; a strict lower level keeps the level above). ProxSuite's
            residual can stall far above ``eps_abs`` at a degenerate vertex with large
            multipliers: a strongly convex, strictly feasible 7-variable problem with five joint
            acceleration rows and two fence rows active (multipliers ~3e3) stayed at 8.5e-7 for
            10000 iterations, whatever ``rho``, ``mu`` or the preconditioner.
        accept_dual: See ``accept_primal``.
        rho: ProxSuite's proximal parameter (its default 1e-6 exceeds the smallest curvature of
            the scaled DCTS objective and made warm-started solves wander: up to hundreds of
            iterations and a false infeasibility verdict in a 2 s run; 1e-10: at most 9).
        warm_start: Start every solve from the previous cycle's solution.
        cold_retry: After a failed warm-started solve, solve once more from a cold start in the
            same cycle; only a cold solve declares a problem infeasible.
    """

    eps_abs: float = Field(default=1e-9, gt=0.0)
    eps_rel: float = Field(default=0.0, ge=0.0)
    max_iter: int = Field(default=100, ge=1)
    max_iter_in: int = Field(default=30, ge=1)
    eps_infeasible: float = Field(default=1e-9, gt=0.0)
    rho: float = Field(default=1e-10, gt=0.0)
    warm_start: bool = True
    cold_retry: bool = True
    recheck_infeasible: bool = True
    accept_primal: float | None = Field(default=None, ge=0.0)
    accept_dual: float | None = Field(default=None, ge=0.0)


class RepairConfig(StrictModel):
    """The fallback of a cycle whose constraint boxes cannot all hold at once (`qp_repair`).

    Attributes:
        enabled: Repair the boxes (False: a cycle with conflicting rows raises `SolverError`).
        hard_constraints: Names of the constraints whose rows are never widened; omitted: every
            joint-limit constraint. The torque rows are always hard.
        tolerance: A soft row counts as violated when the repair's violation exceeds it
            [task units/s²]; a smaller one is left to the solver's tolerance.
        margin: Absolute widening past the repaired point [task units/s²].
        margin_ratio: Extra widening as a fraction of the row's violation (keeps the widened
            rows strictly satisfied at the repaired point, so that the solver does not meet an
            almost single-point feasible set).
        qp: ProxSuite settings of the repair QP; no warm start by default: its objective is
            constant, so the previous solution with its multipliers has zero primal and dual
            residuals for new boxes that still contain it, and ProxSuite (which does not test
            complementarity) takes it after 0 iterations although a row it held has moved away.
    """

    enabled: bool = True
    hard_constraints: list[str] | None = None
    tolerance: float = Field(default=1e-7, gt=0.0)
    margin: float = Field(default=1e-6, ge=0.0)
    margin_ratio: float = Field(default=0.05, ge=0.0)
    qp: ProxQPSettings = Field(default_factory=lambda: ProxQPSettings(max_iter=200, warm_start=False))


class QPOptions(StrictModel):
    """Options every QP solver shares.

    Attributes:
        torque_max: Upper torque limits ``τ_max`` [Nm] (eq. 4.13c / 6.4c), a scalar or one per
            joint; omitted: no torque rows bind (they stay in the QP at ±inf). The hardware limits
            are not seen by the solver factory: give them here (Table 6.1: 100 Nm).
        torque_min: Lower limits ``τ_min`` [Nm]; default ``-torque_max``.
        external_torque_in_tasks: False (default): operational tasks constrain the acceleration
            the command produces, a push adds its natural effect in the task space (as the
            projector solvers do). True: the task equation holds for the real acceleration
            including ``M⁻¹ τ_ext`` (eq. 2.41a-2.43a, 4.13a, 6.4e as printed).
        active_tolerance: A constraint row counts as active when it is within this distance of
            a bound [task units/s²].
        qp: ProxSuite settings.
        repair: What a cycle does whose constraint boxes cannot all hold at once
            (`service.solvers.qp_repair`).
    """

    torque_max: float | list[float] | None = None
    torque_min: float | list[float] | None = None
    external_torque_in_tasks: bool = False
    active_tolerance: float = Field(default=1e-6, gt=0.0)
    qp: ProxQPSettings = Field(default_factory=ProxQPSettings)
    repair: RepairConfig = Field(default_factory=RepairConfig)

    @field_validator("torque_max", "torque_min")
    @classmethod
    def _finite(cls, value: float | list[float] | None) -> float | list[float] | None:
        values = [] if value is None else ([value] if isinstance(value, int | float) else value)
        if any(not math.isfinite(v) for v in values):
            raise ValueError(f"every value must be finite, got {value}")
        return value

    def torque_bounds(self, nv: int) -> tuple[FloatArray, FloatArray]:
        """``(τ_min, τ_max)`` [Nm] for ``nv`` joints (±inf where not limited).

        Raises:
            ConfigError: On a wrong number of values or ``τ_min > τ_max``.
        """
        hi = broadcast_values("torque_max", self.torque_max, nv, math.inf)
        if self.torque_min is None:
            lo = -hi
        else:
            lo = broadcast_values("torque_min", self.torque_min, nv, -math.inf)
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            raise ConfigError(
                f"solver: torque_min > torque_max at joints {bad.tolist()} "
                f"({lo[bad].tolist()} > {hi[bad].tolist()})"
            )
        return lo, hi


def _positive_weights(value: list[float] | None) -> list[float] | None:
    if value is not None and any(not (w > 0.0 and math.isfinite(w)) for w in value):
        raise ValueError(f"every weight must be finite and > 0, got {value}")
    return value


TaskWeightList = Annotated[list[float] | None, AfterValidator(_positive_weights)]
"""Config type of per-task weights: one finite, positive value per task, or none (the default)."""


def task_weights(solver: str, weights: list[float] | None, k: int, default: FloatArray) -> FloatArray:
    """One weight per task: the configured ``weights`` (checked for length) or ``default``.

    Raises:
        ConfigError: If ``weights`` does not have ``k`` values.
    """
    if weights is None:
        return default
    if len(weights) != k:
        raise ConfigError(f"{solver}: weights: expected {k} values (one per task), got {len(weights)}")
    return np.array(weights, dtype=float)


def broadcast_values(key: str, value: float | list[float] | None, n: int, default: float) -> FloatArray:
    """A scalar broadcast to ``n`` values, a list checked to have ``n``, None to ``default``.

    Raises:
        ConfigError: If a list does not have ``n`` values.
    """
    if value is None:
        return np.full(n, default)
    if isinstance(value, int | float):
        return np.full(n, float(value))
    if len(value) != n:
        raise ConfigError(f"solver: {key}: expected a scalar or {n} values, got {len(value)}")
    return np.array(value, dtype=float)


class RegularizationConfig(StrictModel):
    """The null-space regularisation of the QP hierarchies (thesis ch. 6.1).

    Attributes:
        kind: ``mt``: QP-MT, minimise ``‖τ - τ₀‖²`` [HLM⁺18]; ``md``: QP-MD, the joint damping
            task ``‖q̈_τ - q̈_d‖²`` with ``q̈_d = -D q̇`` [DPNMN15 with K = 0]; ``ma``: QP-MA,
            minimise ``‖q̈_τ‖²`` [QA19]; ``none``: no regularisation (the last task must then
            fix the null space, e.g. a joint-space task).
        weight: Weight of the term (weighted QP and GHC: relative to task weights; strict QP:
            unused, the term is its own last level).
        damping: ``D`` of QP-MD [1/s], a scalar or one per joint.
        torque_offset: QP-MT's ``τ₀``: ``none`` minimises the total torque ``‖τ‖``, ``gravity``
            the torque on top of gravity compensation ``‖τ - g‖``.
    """

    kind: Literal["mt", "md", "ma", "none"] = "md"
    weight: float = Field(default=1e-3, gt=0.0)
    damping: float | list[float] = 10.0
    torque_offset: Literal["none", "gravity"] = "none"

    @field_validator("damping")
    @classmethod
    def _non_negative(cls, value: float | list[float]) -> float | list[float]:
        values = [value] if isinstance(value, int | float) else value
        if any(not (math.isfinite(v) and v >= 0.0) for v in values):
            raise ValueError(f"every value must be finite and >= 0, got {value}")
        return value


# ---------------------------------------------------------------------------------- small LAPACK


def _public_eigvalsh(A: FloatArray) -> FloatArray:
    return np.asarray(np.linalg.eigvalsh(A), dtype=np.float64)


eigvalsh: Callable[[FloatArray], FloatArray] = _public_eigvalsh
"""Eigenvalues (ascending) of a symmetric matrix, lower triangle read (per-cycle path: the
generalised ufunc ``numpy.linalg.eigvalsh`` wraps is called directly when it passes a self-test,
about 2.6 µs against 4.9 µs for the eigenvectors too on 5×5)."""

try:  # pragma: no branch - depends on the numpy build
    from numpy.linalg import _umath_linalg as _ul

    def _fast_eigvalsh(A: FloatArray) -> FloatArray:
        w: FloatArray = _ul.eigvalsh_lo(A, signature="d->d")
        return w

    _T = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    if np.allclose(_fast_eigvalsh(_T), np.linalg.eigvalsh(_T), atol=1e-12):
        eigvalsh = _fast_eigvalsh
except (ImportError, AttributeError, TypeError, ValueError):  # pragma: no cover
    pass


# ---------------------------------------------------------------------------------- ProxSuite


_STATUS_OK = proxqp.QPSolverOutput.PROXQP_SOLVED
_STATUS_PRIMAL_INFEASIBLE = proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE
_STATUS_MAX_ITER = proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED
LAST_RESORT_ACCEPT = 1e-6
"""Primal and dual residual within which a last-resort QP takes a solve stalled at ``max_iter``."""
_NO_CERTIFICATE = -1.0
"""``eps_primal_inf`` that turns ProxSuite's primal certificate test off (its threshold
``eps · max(‖dy‖, ‖dz‖)`` is then negative and ``‖Aᵀdy + Cᵀdz‖ <= threshold`` never holds)."""


class DenseQP:
    """A persistent ProxSuite dense QP of fixed size, warm-started every cycle.

    ``min ½ xᵀ H x + gᵀ x  s.t.  A x = b,  l <= C x <= u``. The problem data live in the public
    buffers ``H, g, A, b, C, l, u`` (fill them in place, unused rows at ±inf: ProxSuite 0.8 takes
    infinite bounds as they are, tested with known solutions, so no large finite stand-in is
    needed; ``n_eq = 0`` takes a (0, n) ``A``); `solve` passes
    them to ProxSuite: ``init`` on the first call, ``update`` without a new preconditioner
    afterwards, then ``solve`` from the previous solution. A failed warm-started solve is repeated
    once from a cold ``init`` (``cold_retry``); a "primal infeasible" verdict is rechecked by a
    cold solve without ProxSuite's certificate test (``recheck_infeasible``: that test is wrong
    for lower bounds in ProxSuite 0.8.0 and declares degenerate feasible problems infeasible);
    after a failure the results are cleared and the next call initialises cold.

    Args:
        n: Number of variables.
        n_eq: Number of equality rows.
        n_in: Number of inequality rows.
        settings: Solver options.
        name: Name used in error messages.
        last_resort: The problem's failure has no finer fallback: a stalled solve within
            `LAST_RESORT_ACCEPT` is taken unless the settings say otherwise
            (``ProxQPSettings.accept_primal``).

    Attributes:
        x: Solution of the last successful solve, shape (n,).
        z: Inequality multipliers of the last successful solve, shape (n_in,).
        iterations: Iterations of the last solve (of the retry, if there was one).
        solve_us: Wall time of the last ``update`` + ``solve`` [µs].
        retries: Cold retries so far (after a failed warm-started solve or an infeasibility
            verdict).
        rechecks: Infeasibility verdicts rechecked so far; ``false_verdicts`` of them were
            solved by the recheck (ProxSuite's certificate was wrong).
        inexact: Solves that stopped at ``max_iter`` within the acceptance residuals and were
            taken (``ProxQPSettings.accept_primal``).
    """

    def __init__(
        self, n: int, n_eq: int, n_in: int, settings: ProxQPSettings, name: str, *, last_resort: bool = False
    ) -> None:
        if n < 1 or n_eq < 0 or n_in < 0:
            raise ShapeError(f"{name}: QP sizes must be n >= 1, n_eq >= 0, n_in >= 0, got {n, n_eq, n_in}")
        self.n, self.n_eq, self.n_in, self.name = n, n_eq, n_in, name
        self.H = np.zeros((n, n))
        self.g = np.zeros(n)
        self.A = np.zeros((n_eq, n))
        self.b = np.zeros(n_eq)
        self.C = np.zeros((n_in, n))
        self.l = np.full(n_in, -np.inf)
        self.u = np.full(n_in, np.inf)
        self.x = np.zeros(n)
        self.z = np.zeros(n_in)
        self.iterations = 0
        self.solve_us = 0.0
        self._qp = proxqp.dense.QP(n, n_eq, n_in)
        s = self._qp.settings
        s.eps_abs = settings.eps_abs
        s.eps_rel = settings.eps_rel
        s.max_iter = settings.max_iter
        s.max_iter_in = settings.max_iter_in
        s.eps_primal_inf = settings.eps_infeasible
        self._eps_primal_inf = settings.eps_infeasible
        self._certificate = True
        s.eps_dual_inf = settings.eps_infeasible
        s.default_rho = settings.rho
        s.verbose = False
        s.initial_guess = (
            proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            if settings.warm_start
            else proxqp.InitialGuess.NO_INITIAL_GUESS
        )
        self._fresh = True
        self._cold_retry = settings.cold_retry
        self._recheck = settings.recheck_infeasible
        self.retries = 0
        self.rechecks = 0
        self.false_verdicts = 0
        self.inexact = 0
        default = LAST_RESORT_ACCEPT if last_resort else 0.0
        self._accept_primal = default if settings.accept_primal is None else settings.accept_primal
        self._accept_dual = default if settings.accept_dual is None else settings.accept_dual

    def _close(self, info: proxqp.Info) -> bool:
        """True when a solve stopped at ``max_iter`` within the acceptance residuals."""
        a = self._accept_primal
        return bool(a > 0.0 and info.pri_res <= a and info.dua_res <= self._accept_dual)

    def reset(self) -> None:
        """Forget the warm start: the next `solve` initialises the solver again."""
        self._fresh = True

    def _run(self, cold: bool, certificate: bool = True) -> None:
        qp = self._qp
        if certificate != self._certificate:
            qp.settings.eps_primal_inf = self._eps_primal_inf if certificate else _NO_CERTIFICATE
            self._certificate = certificate
        if cold:
            # A warm start from a failed (e.g. infeasible) result makes ProxSuite report the next,
            # feasible problem infeasible as well: clear the results before initialising again.
            qp.cleanup()
            qp.init(self.H, self.g, self.A, self.b, self.C, self.l, self.u)
            self._fresh = False
        else:
            qp.update(self.H, self.g, self.A, self.b, self.C, self.l, self.u, update_preconditioner=False)
        qp.solve()

    def solve(self) -> FloatArray:
        """Solve the problem held in the buffers.

        Returns:
            ``x`` (the solver's buffer, valid until the next call).

        Raises:
            SolverError: If ProxSuite does not report the problem solved (infeasible, iteration
                limit, also after the cold retry) or returns a non-finite solution; the next
                call starts cold.
        """
        qp = self._qp
        start = time.perf_counter()
        cold = self._fresh
        self._run(cold)
        res = qp.results
        info = res.info
        status = info.status
        verdict = status
        if status != _STATUS_OK:
            recheck = status == _STATUS_PRIMAL_INFEASIBLE and self._recheck
            if not recheck and not cold and self._cold_retry:
                self.retries += 1
                self._run(True)
                res = qp.results
                info = res.info
                status = info.status
            if status == _STATUS_PRIMAL_INFEASIBLE and self._recheck:
                # ProxSuite's certificate can be false (see ProxQPSettings.recheck_infeasible):
                # without it a feasible problem converges, an infeasible one ends at max_iter.
                self.retries += 1
                self.rechecks += 1
                verdict = status
                self._run(True, certificate=False)
                res = qp.results
                info = res.info
                status = info.status
                if status == _STATUS_OK:
                    self.false_verdicts += 1
            if status == _STATUS_MAX_ITER and self._close(info):
                # The last attempt stalled within the acceptance residuals: take it.
                status = _STATUS_OK
                self.inexact += 1
        self.solve_us = (time.perf_counter() - start) * 1e6
        self.iterations = int(info.iter)
        if status != _STATUS_OK:
            self._fresh = True
            how = (
                f"{verdict.name}, then {status.name} without the certificate"
                if verdict != status
                else status.name
            )
            raise SolverError(
                f"{self.name}: QP not solved ({how}) after {self.iterations} iterations, "
                f"primal residual {info.pri_res:.3g}, dual residual {info.dua_res:.3g}"
            )
        x = self.x
        np.copyto(x, res.x)
        # One dot product is NaN/inf when any entry is (or when |x| > 1e154, also an error here).
        if not math.isfinite(float(np.dot(x, x))):
            self._fresh = True
            raise SolverError(f"{self.name}: QP returned a non-finite solution")
        if self.n_in:
            np.copyto(self.z, res.z)
        return x


# ---------------------------------------------------------------------------------- rows


class ConstraintBlock:
    """All constraint rows of the stack as rows in ``q̈_τ`` (eq. 4.13d).

    Args:
        nv: Number of joints.
        constraints: The constraint stack.

    Attributes:
        m: Total number of rows.
        J: Stacked ``J_c ∈ R^{m×nv}``.
        lo: ``c̈_min - J̇_c q̇ - J_c M⁻¹ τ_ext`` (``-inf`` where inactive), shape (m,).
        hi: ``c̈_max - J̇_c q̇ - J_c M⁻¹ τ_ext`` (``+inf`` where inactive), shape (m,).
        ddc_min: Stacked ``c̈_min``; ``ddc_max``: stacked ``c̈_max``; ``drift``:
            ``J̇_c q̇ + J_c M⁻¹ τ_ext`` (what the rows see besides ``J_c q̈_τ``).
    """

    def __init__(self, nv: int, constraints: Sequence[Constraint]) -> None:
        self.constraints = list(constraints)
        self.m = sum(c.dim for c in self.constraints)
        m = self.m
        # The constraints write their rows into one stack and its shaping runs once for all rows
        # (the SJS path's `ConstraintStack`); J, c̈_min and c̈_max are views of its buffers.
        self.stack = ConstraintStack(self.constraints, nv) if m else None
        self.J = self.stack.J if self.stack is not None else np.zeros((0, nv))
        self.lo = np.full(m, -np.inf)
        self.hi = np.full(m, np.inf)
        self.ddc_min = self.stack.lo if self.stack is not None else np.zeros(0)
        self.ddc_max = self.stack.hi if self.stack is not None else np.zeros(0)
        self.drift = np.zeros(m)
        self._Ja = np.zeros(m)
        self._ok = np.zeros(m, dtype=bool)
        self.slices: list[slice] = []
        k = 0
        for c in self.constraints:
            self.slices.append(slice(k, k + c.dim))
            k += c.dim

    def update(self, snap: ModelSnapshot, dt: float, a_ext: FloatArray) -> None:
        """Refresh the rows from the constraints.

        Args:
            snap: Snapshot.
            dt: Control period [s].
            a_ext: ``M⁻¹ τ_ext`` [rad/s²].

        Raises:
            SolverError: If a constraint gives a non-finite row or an empty box (``c̈_min > c̈_max``).
        """
        stack = self.stack
        if stack is None:
            return
        stack.compute(snap, dt)
        drift = self.drift
        np.dot(self.J, a_ext, out=self._Ja)
        np.add(stack.dJdq, self._Ja, out=drift)
        np.subtract(self.ddc_min, drift, out=self.lo)
        np.subtract(self.ddc_max, drift, out=self.hi)
        # One comparison catches an empty box and any NaN that reached the bounds (NaN compares
        # False); the drift's dot product catches a non-finite J_c (through J_c M⁻¹ τ_ext) or
        # J̇_c q̇ that an infinite bound would hide.
        ok = self._ok
        np.less_equal(self.lo, self.hi, out=ok)
        if not ok.all() or not math.isfinite(float(np.dot(drift, drift))):
            bad = np.flatnonzero(~ok).tolist()
            raise SolverError(f"constraint box empty or not finite at rows {bad or 'drift'}")


class TaskBlock:
    """The task stack as stacked rows ``J_i q̈_τ = r_i``.

    OSC tasks hand over ``ẍ_i`` directly. IWIS tasks are realised as in eq. 6.1
    (``ẍ = J M⁻¹ Jᵀ f``): ``ẍ_i = ẍ_d + Λ_i⁻¹ (K e + D ė)`` with ``D`` from double
    diagonalisation of ``Λ_i`` (eq. 2.16); the inverse inertia used is the plain
    ``J_i M⁻¹ J_iᵀ`` unless a solver passes its projected version to `iwis_acceleration`.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        singularity: Thresholds of the smooth inversion of ``Λ⁻¹`` for IWIS tasks.

    Attributes:
        m: Total number of task rows; ``slices[i]``: rows of task ``i``.
        J: Stacked ``J_i``, shape (m, nv).
        ddx: Stacked commanded accelerations ``ẍ_i`` (IWIS: resolved as above), shape (m,).
        drift: Stacked ``J̇_i q̇ + δ_i``, shape (m,).
        target: Stacked ``r_i = ẍ_i - J̇_i q̇ - δ_i``, shape (m,).
        joint_space: Per task, True when it spans the whole joint space (``dim == nv``).
        terms: Per task, the terms of this cycle.
    """

    def __init__(self, nv: int, tasks: Sequence[Task], singularity: SingularityConfig) -> None:
        self.nv = nv
        self.tasks = list(tasks)
        self.m = sum(t.dim for t in self.tasks)
        m = self.m
        self.J = np.zeros((m, nv))
        self.ddx = np.zeros(m)
        self.drift = np.zeros(m)
        self.target = np.zeros(m)
        self._Jflat = self.J.reshape(-1)  # a view: one dot product checks every entry of J
        self.slices: list[slice] = []
        k = 0
        for t in self.tasks:
            self.slices.append(slice(k, k + t.dim))
            k += t.dim
        self.joint_space = [t.dim == nv for t in self.tasks]
        self.iwis = [t.kind is ImpedanceKind.IWIS for t in self.tasks]
        self.any_iwis = any(self.iwis)
        kmax = max((t.dim for t in self.tasks), default=1)
        self._inv = SmoothInverse(kmax, singularity)
        self._L = np.zeros((kmax, kmax))
        self._D = np.zeros((kmax, kmax))
        self._G = np.zeros((kmax, kmax))
        self._MiJT = np.zeros((nv, kmax))
        self._f = np.zeros(kmax)
        z = np.zeros(1)
        self.terms: list[TaskTerms] = [TaskTerms(np.zeros((1, nv)), z, z, z, z, z, z)] * len(self.tasks)

    def update(
        self, snap: ModelSnapshot, t: float, a_ext: FloatArray, compensate: bool, *, resolve_iwis: bool = True
    ) -> None:
        """Compute every task and stack its rows.

        Args:
            snap: Snapshot.
            t: Time [s].
            a_ext: ``M⁻¹ τ_ext`` [rad/s²].
            compensate: Put ``δ_i = J_i M⁻¹ τ_ext`` into the targets of operational tasks.
            resolve_iwis: Resolve IWIS accelerations with the plain task inertia now (a solver
                that uses projected inertias passes False and calls `iwis_acceleration`).

        Raises:
            SolverError: If a task returns non-finite terms.
        """
        for i, (task, sl) in enumerate(zip(self.tasks, self.slices, strict=True)):
            terms = task.compute(snap, t)
            self.terms[i] = terms
            self.J[sl] = terms.J
            self.ddx[sl] = terms.ddx
            self.drift[sl] = terms.dJdq
            if compensate and not self.joint_space[i]:
                self.drift[sl] += terms.J @ a_ext
        # r = ẍ - drift is NaN/inf when an entry of ẍ or of the drift is (inf - inf = NaN).
        np.subtract(self.ddx, self.drift, out=self.target)
        Jf, r = self._Jflat, self.target
        if not math.isfinite(float(np.dot(Jf, Jf)) + float(np.dot(r, r))):
            raise SolverError("task terms are not finite")
        if resolve_iwis and self.any_iwis:
            Mi = snap.M_inv
            for i, sl in enumerate(self.slices):
                if self.iwis[i]:
                    k = sl.stop - sl.start
                    MiJT = self._MiJT[:, :k]
                    G = self._G[:k, :k]
                    np.dot(Mi, self.J[sl].T, out=MiJT)
                    np.dot(self.J[sl], MiJT, out=G)
                    self.iwis_acceleration(i, G)
            np.subtract(self.ddx, self.drift, out=self.target)

    def iwis_acceleration(self, i: int, G: FloatArray) -> None:
        """Resolve task ``i``'s IWIS acceleration ``ẍ_d + G (K e + D ė)`` into ``ddx`` (not ``target``).

        Args:
            i: Task index.
            G: The task's inverse inertia ``Λ⁻¹`` (plain or projected), shape (k, k).
        """
        terms = self.terms[i]
        sl = self.slices[i]
        k = sl.stop - sl.start
        L, D, f = self._L[:k, :k], self._D[:k, :k], self._f[:k]
        self._inv.inverse(G, L)
        if self._inv.regular:
            double_diagonalization_damping(L, terms.stiffness, terms.damping, out=D)
        else:
            psd_damping(L, terms.stiffness, terms.damping, out=D)
        np.dot(D, terms.derror, out=f)
        f += terms.stiffness * terms.error
        self.ddx[sl] = terms.ddx + G @ f

    def effective_scaling(self, ddq_tau: FloatArray, out: FloatArray) -> FloatArray:
        """Per task, the least-squares factor ``s`` of the achieved ``J_i q̈_τ + drift_i ≈ s ẍ_i``.

        1 when the task is realised; ``out[i] = 1`` where ``ẍ_i`` is (nearly) zero.
        """
        for i, sl in enumerate(self.slices):
            xd = self.ddx[sl]
            nn = float(xd @ xd)
            if nn < 1e-18:
                out[i] = 1.0
                continue
            a = self.J[sl] @ ddq_tau + self.drift[sl]
            out[i] = float(a @ xd) / nn
        return out


class AugmentedProjectors:
    """Augmented, dynamically consistent null-space projectors at acceleration level.

    ``N₁ = I``, ``Ĵᵢ = Jᵢ Nᵢ``, ``Λ̂ᵢ⁻¹ = Ĵᵢ M⁻¹ Ĵᵢᵀ = Vᵢ Σᵢ Vᵢᵀ``, ``Λ̂ᵢ = Vᵢ Σᵢ⁺ Vᵢᵀ``
    (eigenvalues at or below ``threshold`` are treated as zero), ``Nᵢ₊₁ = Nᵢ - M⁻¹ Ĵᵢᵀ Λ̂ᵢ Ĵᵢ``
    (the transpose of the torque projectors of eq. 2.28-2.30). ``Nᵢ`` maps a joint acceleration
    into the null space of tasks ``1..i-1`` without accelerating them (``Jⱼ Nᵢ = 0``, ``j < i``).

    Args:
        nv: Number of joints.
        dims: Task dimensions, highest priority first.
        threshold: Eigenvalues of ``Λ̂ᵢ⁻¹`` at or below it count as singular [1/kg or 1/(kg m²)].

    Attributes:
        N: ``N[i]`` = ``Nᵢ ∈ R^{nv×nv}``.
        Jh: ``Jh[i]`` = ``Ĵᵢ``.
        G: ``G[i]`` = ``Λ̂ᵢ⁻¹``.
        sigma: ``sigma[i]`` = eigenvalues of ``Λ̂ᵢ⁻¹`` (ascending); ``V[i]`` its eigenvectors.
        keep: ``keep[i]`` = mask of the non-singular directions.
        rank_loss: True when some level lost a direction in the last `update`.
    """

    def __init__(self, nv: int, dims: Sequence[int], threshold: float) -> None:
        self.nv = nv
        self.dims = list(dims)
        self.threshold = threshold
        self.N = [np.eye(nv) for _ in self.dims]
        self.Jh = [np.zeros((k, nv)) for k in self.dims]
        self.G = [np.zeros((k, k)) for k in self.dims]
        self.sigma = [np.zeros(k) for k in self.dims]
        self.V = [np.eye(k) for k in self.dims]
        self.keep = [np.ones(k, dtype=bool) for k in self.dims]
        self.rank_loss = False
        self._MiJhT = [np.zeros((nv, k)) for k in self.dims]
        self._tmp = np.zeros((nv, nv))

    def update(self, Js: Sequence[FloatArray], M_inv: FloatArray) -> None:
        """Compute the projectors for the task Jacobians ``Js`` (highest priority first).

        ``Js`` may hold fewer levels than ``dims``: the levels after them are left as they are
        (`level` computes one later), ``N`` of the first of them is computed.
        """
        self.rank_loss = False
        for i, J in enumerate(Js):
            self.level(i, J, M_inv)

    def level(self, i: int, J: FloatArray, M_inv: FloatArray) -> None:
        """Compute level ``i`` (``Ĵᵢ``, ``Λ̂ᵢ⁻¹``, its eigen-decomposition) and ``N_{i+1}``.

        Needs ``N[i]`` (levels ``0..i-1`` computed in this cycle); sets ``rank_loss`` when the
        level loses a direction (`update` clears it first).
        """
        N = self.N[i]
        Jh = self.Jh[i]
        if i == 0:
            np.copyto(Jh, J)
        else:
            np.dot(J, N, out=Jh)
        MiJhT = self._MiJhT[i]
        np.dot(M_inv, Jh.T, out=MiJhT)
        G = self.G[i]
        np.dot(Jh, MiJhT, out=G)
        sig, V = lapack.eigh(G)  # symmetric by construction, the lower triangle is read
        self.sigma[i][:] = sig
        self.V[i][:] = V
        keep = self.keep[i]
        np.greater(sig, self.threshold, out=keep)
        if not keep.all():
            self.rank_loss = True
        if i < len(self.dims) - 1:
            # N_{i+1} = N_i - M⁻¹ Ĵᵀ Λ̂ Ĵ with Λ̂ the pseudo-inverse on the kept directions.
            w = np.where(keep, 1.0 / np.where(keep, sig, 1.0), 0.0)
            Lh = (V * w) @ V.T
            np.dot(MiJhT @ Lh, Jh, out=self._tmp)
            np.subtract(N, self._tmp, out=self.N[i + 1])

    def pinv_inertia(self, i: int) -> FloatArray:
        """``Λ̂ᵢ`` (pseudo-inverse of ``Λ̂ᵢ⁻¹`` on its non-singular directions), a new array."""
        sig, V, keep = self.sigma[i], self.V[i], self.keep[i]
        w = np.where(keep, 1.0 / np.where(keep, sig, 1.0), 0.0)
        out: FloatArray = (V * w) @ V.T
        return out


# ---------------------------------------------------------------------------------- skeleton


class QPSolverBase(Solver):
    """Common skeleton of the QP solvers: rows, torque bounds, result and diagnostics.

    Subclasses implement `_solve_qp`, which returns ``q̈_τ``; the base computes
    ``τ = M q̈_τ + ν + g`` (total torque), ``q̈ = q̈_τ + M⁻¹ τ_ext``, the active rows and timing.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack.
        options: Shared options.
        singularity: Thresholds of the IWIS task-inertia inversion.

    Attributes:
        tau_min, tau_max: Torque limits [Nm].
        torque_active: Per joint, 1 where a torque limit is active in the last solution.
        qp_us: ProxSuite time of the last cycle (all QPs) [µs].
        solve_us: Wall time of the last `solve` (tasks, constraints, QPs, result) [µs].
        repair: The repair of conflicting constraint boxes (`service.solvers.qp_repair`), None
            when disabled or without constraint rows.
        repairing: True while the last cycle needed the repair (the next one repairs first).
        repaired_cycles: Cycles solved on repaired boxes so far.

    Raises:
        ShapeError: If a task or constraint was built for another number of joints.
        SolverError: If the task stack is empty.
    """

    name = "qp"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint],
        options: QPOptions,
        singularity: SingularityConfig | None = None,
    ) -> None:
        super().__init__(nv, tasks, constraints)
        if not self.tasks:
            raise SolverError(f"{self.name}: the task stack is empty")
        items = [(t.name, t.nv) for t in self.tasks] + [(c.name, c.nv) for c in self.constraints]
        for name, item_nv in items:
            if item_nv != nv:
                raise ShapeError(f"{name!r}: built for nv={item_nv}, solver has nv={nv}")
        self.options = options
        self.tau_min, self.tau_max = options.torque_bounds(nv)
        self.task_rows = TaskBlock(nv, self.tasks, singularity or SingularityConfig())
        self.rows = ConstraintBlock(nv, self.constraints)
        n = nv
        self.a_ext = np.zeros(n)
        self.tau_lo = np.zeros(n)
        self.tau_hi = np.zeros(n)
        self.ddq_tau = np.zeros(n)
        self.torque_active = np.zeros(n)
        self.qp_us = 0.0
        self.solve_us = 0.0
        self._h = np.zeros(n)
        self._v = np.zeros(max(n, self.rows.m))
        self._gap_lo = np.zeros(max(n, self.rows.m))
        self._gap_hi = np.zeros(max(n, self.rows.m))
        # The repair of conflicting boxes (imported here: qp_repair builds on this module).
        from service.solvers.qp_repair import BoxRepair

        self.repair: BoxRepair | None = (
            BoxRepair(nv, self.rows.constraints, self.rows.slices, options.repair, self.name)
            if options.repair.enabled and self.rows.m
            else None
        )
        self.repairing = False
        self.repaired_cycles = 0

    def solve(self, snap: ModelSnapshot, t: float, dt: float, tau_ext: FloatArray) -> SolverResult:
        """Compute the torque for this cycle.

        Args:
            snap: The cycle's model snapshot.
            t: Time [s].
            dt: Control period [s].
            tau_ext: Measured/estimated external joint torque [Nm], shape (nv,).

        Returns:
            The shared result: total torque ``τ`` (incl. ``g``), predicted ``q̈`` (incl.
            ``M⁻¹ τ_ext``) and diagnostics.

        Raises:
            SolverError: If a QP is infeasible or fails, or the rows are not finite.
        """
        start = time.perf_counter()
        if tau_ext.shape != (self.nv,) or not math.isfinite(float(np.dot(tau_ext, tau_ext))):
            check_shape("tau_ext", tau_ext, (self.nv,))
            raise SolverError(f"{self.name}: tau_ext is not finite")
        res = self.result
        diag = res.diag
        diag.events.clear()
        diag.iterations = 0
        diag.stopped = False
        np.dot(snap.M_inv, tau_ext, out=self.a_ext)
        self.rows.update(snap, dt, self.a_ext)
        np.add(snap.nu, snap.g, out=self._h)
        np.subtract(self.tau_min, self._h, out=self.tau_lo)
        np.subtract(self.tau_max, self._h, out=self.tau_hi)
        self.qp_us = 0.0
        ddq = self._solve_with_repair(snap, t, dt)
        np.copyto(self.ddq_tau, ddq)
        # τ = M q̈_τ + ν + g; the prediction adds the external torque's acceleration.
        np.dot(snap.M, ddq, out=res.tau)
        res.tau += self._h
        np.add(ddq, self.a_ext, out=res.ddq)
        if not math.isfinite(float(np.dot(res.tau, res.tau))):
            raise SolverError(f"{self.name}: non-finite torque")
        self._mark_active(snap, ddq)
        self.solve_us = (time.perf_counter() - start) * 1e6
        return res

    def _solve_with_repair(self, snap: ModelSnapshot, t: float, dt: float) -> FloatArray:
        """`_solve_qp`, on repaired boxes when the constraint rows cannot all hold (`qp_repair`).

        While the last cycle needed a repair, the boxes are repaired before the solve (a
        conflict lasts hundreds of cycles; a solve that fails first costs its full iteration
        limit). Otherwise a failed solve is followed by a repair and, if a box was widened, a
        second solve; if the rows can all hold, the failure stands.
        """
        rep = self.repair
        if rep is None:
            return self._solve_qp(snap, t, dt)
        repaired = False
        if self.repairing:
            repaired = self._repair_boxes(snap)
            self.repairing = repaired
        try:
            return self._solve_qp(snap, t, dt)
        except SolverError as exc:
            if repaired or not self._repair_boxes(snap):
                raise
            self.repairing = True
            self.result.diag.events.append(f"{self.name}: constraint boxes repaired after: {exc}")
            return self._solve_qp(snap, t, dt)

    def _repair_boxes(self, snap: ModelSnapshot) -> bool:
        rep = self.repair
        if rep is None:  # pragma: no cover - guarded by the caller
            return False
        rows = self.rows
        try:
            widened = rep.repair(snap.M, self.tau_lo, self.tau_hi, rows.J, rows.lo, rows.hi)
        finally:
            self.qp_us += rep.qp.solve_us
            self.result.diag.iterations += rep.qp.iterations
        if widened:
            self.repaired_cycles += 1
            self.result.diag.events.append(
                f"{self.name}: constraint rows conflict: {int(rep.widened.sum())} soft rows widened by up "
                f"to {float(rep.violation.max()):.3g}"
            )
        return widened

    @abstractmethod
    def _solve_qp(self, snap: ModelSnapshot, t: float, dt: float) -> FloatArray:
        """Refresh the task rows, solve the QP(s) and return ``q̈_τ`` (shape (nv,)).

        Called with ``self.rows``, ``self.a_ext``, ``self.tau_lo``/``tau_hi`` (bounds of
        ``M q̈_τ``) refreshed; adds its ProxSuite time to ``self.qp_us`` and its iterations to
        ``self.result.diag.iterations``; fills ``self.result.diag.scaling``.
        """

    def _mark_active(self, snap: ModelSnapshot, ddq: FloatArray) -> None:
        tol = self.options.active_tolerance
        m = self.rows.m
        active = self.result.diag.active
        if m:
            v, lo, hi = self._v[:m], self._gap_lo[:m], self._gap_hi[:m]
            np.dot(self.rows.J, ddq, out=v)
            # Active: within tol of a bound (distance to the nearer bound, inf for inactive rows).
            np.subtract(v, self.rows.lo, out=lo)
            np.subtract(self.rows.hi, v, out=hi)
            np.minimum(lo, hi, out=lo)
            np.less_equal(lo, tol, out=active, casting="unsafe")
        # The torque rows bound M q̈_τ = τ - ν - g, i.e. τ itself within [τ_min, τ_max].
        n = self.nv
        tau = self.result.tau
        lo, hi = self._gap_lo[:n], self._gap_hi[:n]
        np.subtract(tau, self.tau_min, out=lo)
        np.subtract(self.tau_max, tau, out=hi)
        np.minimum(lo, hi, out=lo)
        np.less_equal(lo, 1e3 * tol, out=self.torque_active, casting="unsafe")

    # helpers shared by the subclasses -------------------------------------------------

    def _fill_inequalities(self, qp: DenseQP, B: FloatArray | None, M: FloatArray) -> None:
        """Write the torque rows and the constraint rows into ``qp.C[:nv + m]`` / ``l`` / ``u``.

        Args:
            qp: The QP.
            B: Map from the QP variables to ``q̈_τ`` (``q̈_τ = B x``); None when ``x[:nv] = q̈_τ``.
            M: The joint-space inertia.
        """
        n, m = self.nv, self.rows.m
        C = qp.C
        if B is None:
            C[:n, :n] = M
            if m:
                C[n : n + m, :n] = self.rows.J
        else:
            np.dot(M, B, out=C[:n])
            if m:
                np.dot(self.rows.J, B, out=C[n : n + m])
        qp.l[:n] = self.tau_lo
        qp.u[:n] = self.tau_hi
        if m:
            qp.l[n : n + m] = self.rows.lo
            qp.u[n : n + m] = self.rows.hi


def regularization_terms(
    reg: RegularizationConfig,
    D: FloatArray,
    snap: ModelSnapshot,
    H: FloatArray,
    g: FloatArray,
    weight: float,
) -> None:
    """Add ``weight ×`` the regularisation (QP-MT/MD/MA) in ``q̈_τ`` to ``H`` and ``g`` (½xᵀHx + gᵀx).

    QP-MT: ``‖τ - τ₀‖² = ‖M q̈_τ + ν + g - τ₀‖²``; QP-MD: ``‖q̈_τ + D q̇‖²``; QP-MA: ``‖q̈_τ‖²``.

    Args:
        reg: The regularisation.
        D: QP-MD damping per joint [1/s].
        snap: Snapshot.
        H: Hessian block of ``q̈_τ`` (nv×nv), added to in place.
        g: Linear term of ``q̈_τ`` (nv,), added to in place.
        weight: Weight of the term.
    """
    if reg.kind == "none":
        return
    w2 = 2.0 * weight
    n = H.shape[0]
    if reg.kind == "mt":
        M = snap.M
        H += w2 * (M @ M)
        off = snap.nu + snap.g if reg.torque_offset == "none" else snap.nu
        g += w2 * (M @ off)
    else:
        H[np.diag_indices(n)] += w2
        if reg.kind == "md":
            g += w2 * (D * snap.dq)
