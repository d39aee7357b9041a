"""SJS when the task cannot be met inside the boxes: the saturation order must not chatter.

Case (``configs/scenarios/ch3_velocity_circle_sjs.yaml`` started at ``q = [0, 80, 0, -90, 0,
90, 0]°``): from t ≈ 12.2 s joint 2 sits at its position limit and joint 3 at its 15°/s velocity
limit, so the circle is out of reach. With the literal greedy order (largest violation first)
the first two candidates, joint 2's position row and joint 4's acceleration row, were violated
by nearly the same amount (514 vs 528 °/s²); which one came first decided the null space of the
rest, joints 4-7 ended at opposite corners of their ±300 °/s² boxes, the next cycle's state
reversed the tie, and the saturated set alternated every cycle (380-440 of 800 cycles flipped
sign on joints 4-7 in the full run). The hysteretic order (`SaturationConfig.order`) saturates
last cycle's violated rows first and removes it.

Short form: the scenario's stack and the state of the full MuJoCo run at t = 12.0 s, integrated
here with pinocchio's ABA (0.5 ms steps, torque held over the 5 ms control period) to 13.4 s,
the velocity estimated as the controller does (filtered differences of the positions).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from service.config.scenario import load_scenario
from service.control.build import build_controller
from service.solvers.projector import ProjectorSolver

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs/scenarios/ch3_velocity_circle_sjs.yaml"
Q_START = [0.0, 80.0, 0.0, -90.0, 0.0, 90.0, 0.0]  # [deg]
# State of the full run (MuJoCo, greedy order) at t = 12.0 s, 0.2 s before the chatter began.
T0 = 12.0
Q0 = [-0.9402951664123473, 1.868555786775789, -0.4739410830386456, -0.5190154947544625,
      -2.2193066201677905, -0.300961090516828, -0.5884592427291415]
DQ0 = [-0.06450478101548046, 0.16584525865827238, 0.18161534136244276, 0.15764594454282668,
       -0.11848629533342797, -0.03483065754174676, -0.02540187297253535]
T1 = 13.4
WINDOW = 12.4  # measures from here to T1 (joint 2 reaches its position limit at 12.31 s)


@dataclass(frozen=True)
class Measures:
    """Chatter measures over the window [WINDOW, T1)."""

    cycles: int
    flips: np.ndarray  # sign changes of q̈ per joint
    tau_hf: np.ndarray  # torque RMS above 2 Hz per joint [Nm]
    err_rms: float  # task error RMS [m]
    set_changes: int  # cycles whose saturated set (rows and order) differs from the last one's


def run(order: str) -> Measures:
    cfg, rc = load_scenario(SCENARIO, overrides={"controller.solver.saturation.order": order})
    dt = cfg.sim.control_period
    ctrl = build_controller(cfg.controller, rc, dt)
    solver = ctrl.solver
    assert isinstance(solver, ProjectorSolver) and solver.sjs is not None
    model = ctrl.model
    # The circle starts where the tcp was at the start of the run (the controller resets its
    # tasks on the first commanding cycle).
    start = model.update(np.radians(Q_START), np.zeros(7), 0.0)
    for task in ctrl.tasks:
        task.reset(start, 0.0)
    q, dq = np.array(Q0), np.array(DQ0)
    sub = 10
    h = dt / sub
    zero = np.zeros(7)
    ts, ddqs, taus, errs, sets = [], [], [], [], []
    t = T0
    est = ctrl.velocity  # the controller's own estimate from the measured positions
    est.reset(q, dq)
    hint = None
    for _ in range(round((T1 - T0) / dt)):
        snap = model.update(q, est.update(q, hint))
        res = solver.solve(snap, t, dt, zero)
        hint = res.ddq.copy()
        assert not res.diag.stopped, res.diag.events
        tau = res.tau.copy()
        if t >= WINDOW - 1e-9:
            ts.append(t)
            ddqs.append(model.forward_dynamics(q, dq, tau))
            taus.append(tau)
            errs.append(float(np.linalg.norm(solver.levels[0].terms.error)))
            sets.append(tuple(solver.sjs.sat_rows))
        for _ in range(sub):  # semi-implicit Euler with the torque held
            dq = dq + h * model.forward_dynamics(q, dq, tau)
            q = q + h * dq
        t += dt
    ddq = np.array(ddqs)
    # Sign changes of q̈ per joint, counting only accelerations above 5 °/s² (a joint held at a
    # limit has q̈ ≈ 0 with rounding-level signs).
    signs = np.where(np.abs(ddq) > np.radians(5.0), np.sign(ddq), 0.0)
    flips = []
    for col in signs.T:
        nz = col[col != 0.0]
        flips.append(int(np.count_nonzero(nz[1:] != nz[:-1])))
    # Torque RMS above 2 Hz per joint: FFT high-pass of the window after removing its linear
    # trend (else the jump between the window's ends leaks into every frequency).
    x = np.array(taus)
    tt = np.array(ts) - ts[0]
    trend = np.polynomial.polynomial.polyfit(tt, x, 1)
    spec = np.fft.rfft(x - np.polynomial.polynomial.polyval(tt, trend).T, axis=0)
    spec[np.fft.rfftfreq(len(x), dt) < 2.0] = 0.0
    hp = np.fft.irfft(spec, n=len(x), axis=0)
    return Measures(
        cycles=len(ts),
        flips=np.array(flips),
        tau_hf=np.sqrt((hp**2).mean(axis=0)),
        err_rms=float(np.sqrt(np.mean(np.square(errs)))),
        set_changes=sum(a != b for a, b in itertools.pairwise(sets)),
    )


@pytest.fixture(scope="module")
def runs() -> dict[str, Measures]:
    return {order: run(order) for order in ("greedy", "hysteretic")}


def test_hysteretic_order_removes_the_chatter_of_an_unreachable_task(runs: dict[str, Measures]) -> None:
    g, h = runs["greedy"], runs["hysteretic"]
    for name, r in runs.items():
        print(f"\n{name}: {r.cycles} cycles, q̈ sign changes per joint {r.flips.tolist()}, "
              f"τ RMS above 2 Hz {np.round(r.tau_hf, 3).tolist()} Nm, "
              f"saturated set changed {r.set_changes} times, task error RMS {r.err_rms * 1e3:.1f} mm")
    # The reproduction: the greedy order chatters on joints 4-7.
    assert g.flips[3:].min() > 0.3 * g.cycles
    assert g.tau_hf.max() > 1.0
    # The fix: a handful of sign changes, no torque above 2 Hz worth the name.
    assert h.flips.max() <= 10
    assert h.tau_hf.max() < 0.1 * g.tau_hf.max() and h.tau_hf.max() < 0.3
    assert h.set_changes <= 10
    # Tracking does not get worse (the task is out of reach either way).
    assert h.err_rms <= g.err_rms + 1e-3
