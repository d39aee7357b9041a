"""Thesis 4.6.3 with the cheaper stack of `r1_osc_posture.yaml` / `r2_osc_posture.yaml` (one OSC
posture instead of the IWIS posture and joint damping), in one process: the avoidance holds as
with the thesis stack, and robot 1's solver takes the closed form."""

from __future__ import annotations

import numpy as np
from two_arms_inprocess import run_inprocess, shortest

D_S = 0.04
V_MAX = 0.4


def test_osc_posture_stack_keeps_the_safe_distance_with_the_closed_form() -> None:
    run = run_inprocess(2500, r1="r1_osc_posture.yaml", r2="r2_osc_posture.yaml")
    d = shortest(run)
    closing = -np.diff(d) / 1e-3  # the shortest distance's rate of decrease [m/s]
    near = d[1:] < D_S + 0.1
    print(f"min distance {d.min():.4f} m at {run.t[int(d.argmin())]:.3f} s; peak closing speed within "
          f"d_s + 0.1 m {closing[near].max():.3f} m/s; closed form in {run.closed_form.mean() * 100:.1f} % "
          f"of the cycles; failures {run.failures}")
    # the arms come close (the avoidance is exercised) and robot 1 never goes below d_s by > 1 mm
    assert d.min() < D_S + 0.005
    assert d.min() >= D_S - 1e-3
    # near the obstacle the closing speed stays at v_max (a min over rows: its rate is a row's)
    assert closing[near].max() < V_MAX + 0.02
    assert run.failures == 0 and not any("solver_error" in e for e in run.events)
    # the closed form, also with rows saturated (the SJS loop's rank updates, not hierarchy passes);
    # the other cycles (13.5 % measured) invert the TCP task's inertia below the saturated rows
    # smoothly (neither exactly nor cut), which the closed form does not cover: level by level there
    assert run.closed_form.mean() > 0.8
