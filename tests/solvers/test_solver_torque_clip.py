"""The ``torque_clip`` baseline of the projector solvers (thesis ch. 6: naive torque clipping)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError
from solver_doubles import FrameTask, JointDamping, JointLimitBox, random_state

from service.errors import ShapeError
from service.model.robot_model import RobotModel
from service.solvers.augmented import AugmentedConfig, AugmentedProjectorSolver
from service.solvers.factory import SolverConfig, build_solver
from service.solvers.projector import ProjectorSolver
from service.solvers.successive import SuccessiveConfig, SuccessiveProjectorSolver

DT = 1e-3
CASES = [(AugmentedProjectorSolver, AugmentedConfig), (SuccessiveProjectorSolver, SuccessiveConfig)]


def pair(model: RobotModel, cls: type[ProjectorSolver], cfg_cls: type, clip: float | list[float],
         constraints: bool) -> tuple[FrameTask, ProjectorSolver, FrameTask, ProjectorSolver]:
    tasks: list[FrameTask] = []
    solvers: list[ProjectorSolver] = []
    for c in (None, clip):
        task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
        limits = [JointLimitBox(model.q_min + 0.2, model.q_max - 0.2, model.dq_max, np.full(7, 20.0))]
        solver = cls(7, [task, JointDamping(7, 5.0)], limits if constraints else [],
                     config=cfg_cls(torque_clip=c))
        tasks.append(task)
        solvers.append(solver)
    return tasks[0], solvers[0], tasks[1], solvers[1]


@pytest.mark.parametrize(("cls", "cfg_cls"), CASES)
@pytest.mark.parametrize("constraints", [False, True])
@pytest.mark.parametrize("clip", [40.0, [60.0, 60.0, 40.0, 40.0, 15.0, 8.0, 8.0]])
def test_clipped_torque_never_exceeds_the_clip_and_equals_the_unclipped_inside(
    model: RobotModel, rng: np.random.Generator, cls: type[ProjectorSolver], cfg_cls: type,
    constraints: bool, clip: float | list[float],
) -> None:
    task0, plain, task1, clipped = pair(model, cls, cfg_cls, clip, constraints)
    c = np.broadcast_to(np.asarray(clip), (7,))
    bound = inside = 0
    events: list[str] = []
    for _ in range(60):
        q, dq = random_state(model, rng)
        ddx = rng.normal(0.0, 1.0, 3) * rng.choice([0.1, 30.0])  # some torques far outside the clip
        task0.ddx = task1.ddx = ddx
        tau_ext = rng.normal(0.0, 1.0, 7)
        snap = model.update(q, dq)
        ref = plain.solve(snap, 0.0, DT, tau_ext)
        res = clipped.solve(snap, 0.0, DT, tau_ext)
        assert ref.diag.stopped == res.diag.stopped
        if ref.diag.stopped:
            plain.release_stop()
            clipped.release_stop()
        tau_ref = ref.tau
        assert np.all(np.abs(res.tau) <= c)
        np.testing.assert_array_equal(res.tau, np.clip(tau_ref, -c, c))
        np.testing.assert_array_equal(clipped.unclipped_tau, tau_ref)
        free = np.abs(tau_ref) <= c
        np.testing.assert_array_equal(res.tau[free], tau_ref[free])  # bitwise equal inside
        # The predicted q̈ is the one of the torque actually sent (pinocchio ABA).
        np.testing.assert_allclose(res.ddq, model.forward_dynamics(q, dq, res.tau + tau_ext), atol=1e-8)
        bound += int(not free.all())
        inside += int(free.all())
        events += [e for e in res.diag.events if "torque_clip" in e]
    print(f"\n{cls.name}, clip {clip}: bound in {bound} of 60 cycles, {len(events)} events")
    assert bound >= 3 and inside >= 3  # both cases met
    assert clipped.clipped_cycles == bound
    assert any("binds" in e for e in events) and any("released" in e for e in events)
    assert len(events) <= 2 * min(bound, inside) + 1  # raised on changes, not every cycle


def test_factory_and_validation(model: RobotModel) -> None:
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    cfg = TypeAdapter(SolverConfig).validate_python({"kind": "augmented", "torque_clip": 100.0})
    solver = build_solver(cfg, 7, [task, JointDamping(7, 5.0)], [])
    assert isinstance(solver, ProjectorSolver) and solver.config.torque_clip == 100.0
    assert isinstance(cfg, AugmentedConfig)
    default = TypeAdapter(SolverConfig).validate_python({"kind": "successive"})
    assert isinstance(default, SuccessiveConfig) and default.torque_clip is None
    with pytest.raises(ValidationError):
        AugmentedConfig(torque_clip=-1.0)
    with pytest.raises(ValidationError):
        AugmentedConfig(torque_clip=[100.0, 0.0])
    with pytest.raises(ShapeError, match="expected 1 or nv=7"):
        AugmentedProjectorSolver(7, [task], config=AugmentedConfig(torque_clip=[100.0] * 6))
