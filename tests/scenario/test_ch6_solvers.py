"""Thesis ch. 6 solver comparisons on the MuJoCo LBR: short forms by default, full studies marked long."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.config.robot import load_robot_config
from service.config.scenario import load_scenario
from service.model.robot_model import RobotModel
from service.scenario.recording import Recording
from service.scenario.runner import run_scenario
from service.scenario.study import run_study
from service.scenario.thesis.ch6 import (
    DRILL_NEWTON_WINDOW,
    Ch6Series,
    energy_numbers,
    newton_acceleration,
    path_distance,
    replay,
    rest_energy_ratios,
    star_path,
)
from service.solvers.augmented import AugmentedProjectorSolver
from service.solvers.qp_strict import StrictQPConfig, StrictQPSolver
from service.tasks.factory import build_task
from service.tasks.quaternion import quat_from_matrix

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "configs" / "scenarios"
STUD = ROOT / "configs" / "studies"

OSC: dict[str, Any] = {"kind": "augmented"}
DCTS: dict[str, Any] = {"kind": "dcts", "external_torque_in_tasks": True}
QP_MT: dict[str, Any] = {"kind": "qp_strict", "external_torque_in_tasks": True,
                         "regularization": {"kind": "mt", "torque_offset": "gravity"}}
QP_MD: dict[str, Any] = {"kind": "qp_strict", "external_torque_in_tasks": True,
                         "regularization": {"kind": "md", "damping": 10.0}}


def _run(name: str, tmp: Path, solver: dict[str, Any], **overrides: Any) -> tuple[dict[str, Any], Ch6Series]:
    cfg, robot = load_scenario(SCEN / name, {"controller.solver": solver, **overrides})
    res = run_scenario(cfg, robot, tmp, progress=False, figures=False)
    return res.report, replay(Recording.load(res.series_path), cfg, robot)


@pytest.mark.parametrize("name", ["ch6_rotation.yaml", "ch6_rotation_b.yaml"])
def test_rotation_target_is_15_deg_about_world_x(name: str) -> None:
    """The scenario's target quaternion is R_x(15°) R_0 at its start configuration."""
    cfg, robot = load_scenario(SCEN / name)
    snap = RobotModel(robot).update(np.array(cfg.initial.q), np.zeros(7), 0.0)
    a = math.radians(15.0)
    Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    want = quat_from_matrix(Rx @ snap.frame("tcp").R)
    got = np.array(cfg.controller.tasks[0].quaternion_wxyz)  # type: ignore[union-attr]
    assert min(np.abs(want - got).max(), np.abs(want + got).max()) < 1e-7


def test_rotation_short(tmp_path: Path) -> None:
    """Fig. 6.1-6.2 in 0.6 s: QP-MD spends far more acceleration energy than OSC; OSC's null-space
    kinetic energy stays near zero while QP-MT's and QP-MD's do not."""
    out = {}
    for label, solver in (("osc", OSC), ("qp_mt", QP_MT), ("qp_md", QP_MD)):
        report, s = _run("ch6_rotation.yaml", tmp_path / label, solver, duration=0.6)
        assert report["ok"]
        out[label] = energy_numbers(s)
    print("rotation short:", json.dumps(out))
    osc, mt, md = out["osc"], out["qp_mt"], out["qp_md"]
    assert md["acceleration_energy_mean"] > 8.0 * osc["acceleration_energy_mean"]
    assert mt["acceleration_energy_mean"] > osc["acceleration_energy_mean"]
    assert osc["null_kinetic_max_j"] < 1e-2 * mt["null_kinetic_max_j"]
    assert mt["null_kinetic_max_j"] < md["null_kinetic_max_j"]
    # All three realise the task alike (Fig. 6.1(a) / 6.2(a)).
    assert mt["task_kinetic_max_j"] == pytest.approx(osc["task_kinetic_max_j"], rel=0.2)
    assert md["task_kinetic_max_j"] == pytest.approx(osc["task_kinetic_max_j"], rel=0.2)


@pytest.mark.parametrize(("name", "lo", "hi"), [("ch6_rotation.yaml", 10.0, 16.0),
                                                ("ch6_rotation_b.yaml", 40.0, 60.0)])
def test_rest_energy_ratio_is_the_solvers_and_set_by_the_posture(name: str, lo: float, hi: float) -> None:
    """At the start (rest) the closed-form QP-MD/OSC and QP-MT/OSC ratios of eq. 6.3 equal the
    ratios of the solvers' own first torques; the two postures give about 13 and about 50."""
    cfg, robot = load_scenario(SCEN / name)
    model = RobotModel(robot)
    snap = model.update(np.array(cfg.initial.q), np.zeros(7), 0.0)
    task = build_task(cfg.controller.tasks[0], model)
    task.reset(snap, 0.0)
    terms = task.compute(snap, 0.0)
    closed = rest_energy_ratios(snap, terms.J, terms.ddx - terms.dJdq)
    zero = np.zeros(7)

    def energy(solver: AugmentedProjectorSolver | StrictQPSolver) -> float:
        tc = solver.solve(snap, 0.0, 1e-3, zero).tau - np.asarray(snap.g)
        return 0.5 * float(tc @ snap.M_inv @ tc)

    e_osc = energy(AugmentedProjectorSolver(7, [task]))
    for kind, reg in (("qp_md", {"kind": "md", "damping": 10.0}),
                      ("qp_mt", {"kind": "mt", "torque_offset": "gravity"})):
        cfg_qp = StrictQPConfig.model_validate({"regularization": reg})
        ratio = energy(StrictQPSolver(7, [task], config=cfg_qp)) / e_osc
        print(f"{name} {kind}: closed form {closed[kind]:.3f}, solvers {ratio:.3f}")
        assert ratio == pytest.approx(closed[kind], rel=1e-5)
    assert lo < closed["qp_md"] < hi


def test_rotation_b_short(tmp_path: Path) -> None:
    """From the second posture the measured QP-MD/OSC ratio is about 50 (thesis: about 50)."""
    e = {}
    for label, solver in (("osc", OSC), ("qp_md", QP_MD)):
        report, s = _run("ch6_rotation_b.yaml", tmp_path / label, solver, duration=0.3)
        assert report["ok"]
        e[label] = (float(s.e_acc.mean()), float(s.e_acc.max()))
    mean, peak = e["qp_md"][0] / e["osc"][0], e["qp_md"][1] / e["osc"][1]
    print(f"rotation_b short: QP-MD/OSC mean {mean:.1f}, peak {peak:.1f}")
    assert 40.0 < mean < 60.0 and 40.0 < peak < 60.0


def _rest_vertical_accelerations(q: np.ndarray, model: RobotModel) -> tuple[float, float]:
    """Tool's vertical acceleration at rest under the weight when the 2-D rotation rows compensate
    ``J M⁻¹ τ_ext``: dynamically consistent (DCTS, eq. 6.4e) and Euclidean (QP-MD, eq. 2.42)."""
    s = model.update(q, np.zeros(7), 0.0)
    f = s.frame("tcp")
    J, Jp = f.J[[3, 4]], f.J[:3]
    a0 = s.M_inv @ (Jp.T @ np.array([0.0, 0.0, -40.221]))
    lam = np.linalg.inv(J @ s.M_inv @ J.T)
    a_dc = a0 - s.M_inv @ J.T @ lam @ J @ a0
    a_eu = a0 - np.linalg.pinv(J) @ J @ a0
    return float((Jp @ a_dc)[2]), float((Jp @ a_eu)[2])


def test_payload_rest_reaction_signs() -> None:
    """At rest the dynamically consistent reaction always falls; the Euclidean one rises in some
    tool-down postures, among them the scenario's start."""
    cfg, robot = load_scenario(SCEN / "ch6_payload.yaml")
    model = RobotModel(robot)
    dc, eu = _rest_vertical_accelerations(np.array(cfg.initial.q), model)
    print(f"scenario start: DCTS z̈ = {dc:.2f}, QP-MD z̈ = {eu:.2f} m/s²")
    assert dc < 0.0 < eu
    rng = np.random.default_rng(0)
    lo = np.radians([-30, 20, -30, -110, -30, 30, -30])
    hi = np.radians([30, 70, 30, -60, 30, 100, 30])
    up = 0
    for _ in range(200):
        dc, eu = _rest_vertical_accelerations(rng.uniform(lo, hi), model)
        assert dc < 0.0
        up += eu > 0.0
    assert up > 0


def test_payload_short(tmp_path: Path) -> None:
    """6.2.2 in 0.1 s: OSC and DCTS fall, QP-MD moves up (Fig. 6.9)."""
    dz = {}
    for label, solver in (("osc", OSC), ("dcts", DCTS), ("qp_md", QP_MD)):
        report, s = _run("ch6_payload.yaml", tmp_path / label, solver, duration=0.1)
        assert report["ok"]
        dz[label] = float(s.x[-1, 2] - s.x[0, 2])
        assert s.error.max() < 0.1
    print("payload short dz [m]:", dz)
    assert dz["osc"] < -0.01 and dz["dcts"] < -0.01
    assert dz["qp_md"] > 0.01


def test_drill_starts_perpendicular_and_joint7_outside_the_task() -> None:
    """The drill (tool z) points straight down at the start, so the task's world-x/y rotation rows
    do not contain joint 7 (a tilted start put it there, and QP-MT spun the light joint)."""
    cfg, robot = load_scenario(SCEN / "ch6_drill.yaml")
    f = RobotModel(robot).update(np.array(cfg.initial.q), np.zeros(7), 0.0).frame("tcp")
    assert np.allclose(f.R[:, 2], [0.0, 0.0, -1.0], atol=1e-7)
    assert np.abs(f.J[[3, 4], 6]).max() < 1e-7


def test_newton_acceleration_against_constrained_dynamics() -> None:
    """`newton_acceleration` equals the tool acceleration of the constrained dynamics
    ``[M Jᵀ; J 0] [q̈; -λ] = [J_pᵀ f; 0]`` (Gauss's principle with the task rows held), solved
    independently as one linear system, at random states."""
    robot = load_robot_config(ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml")
    model = RobotModel(robot)
    rng = np.random.default_rng(3)
    for _ in range(10):
        snap = model.update(rng.uniform(-1.5, 1.5, 7), np.zeros(7), 0.0)
        f = snap.frame("tcp")
        J = f.J[[3, 4]]
        force = rng.normal(size=3) * 10.0
        kkt = np.block([[snap.M, J.T], [J, np.zeros((2, 2))]])
        ddq = np.linalg.solve(kkt, np.concatenate([f.J[:3].T @ force, np.zeros(2)]))[:7]
        assert np.allclose(newton_acceleration(snap, J, force), f.J[:3] @ ddq, rtol=1e-8, atol=1e-10)


def test_drill_short(tmp_path: Path) -> None:
    """The first 155 ms of the drill push (Fig. 6.3-6.4): every run ok within the hardware
    velocity limits; OSC and QP-MT move the tool with the force, QP-MD first against it, with far
    more kinetic energy; DCTS equals OSC while no limit binds; with τ_ext in its rows DCTS holds the
    orientation and the tool accelerates as Newton says (ẍ = Λ⁻¹ f, `newton_acceleration`)."""
    cfg, robot = load_scenario(SCEN / "ch6_drill.yaml")
    snap = RobotModel(robot).update(np.array(cfg.initial.q), np.zeros(7), 0.0)
    f = snap.frame("tcp")
    a_newton = newton_acceleration(snap, f.J[[3, 4]], np.array(cfg.sim.wrenches[0].force))
    v_max = np.array(robot.limits.velocity_max)
    out: dict[str, dict[str, Any]] = {}
    series: dict[str, Ch6Series] = {}
    no_ext = {"external_torque_in_tasks": False}
    for label, solver in (("osc", OSC), ("dcts", {"kind": "dcts"}), ("qp_mt", {**QP_MT, **no_ext}),
                          ("qp_md", {**QP_MD, **no_ext}), ("dcts_ext", DCTS)):
        report, s = _run("ch6_drill.yaml", tmp_path / label, solver, duration=0.35)
        assert report["ok"]
        on = np.flatnonzero(s.pushed > 0)
        win = (s.t >= s.t[on[0]] + DRILL_NEWTON_WINDOW[0]) & (s.t <= s.t[on[0]] + DRILL_NEWTON_WINDOW[1])
        series[label] = s
        out[label] = {"dx_mm": 1e3 * float(s.x[-1, 0] - s.x[0, 0]),
                      "kinetic_j": float(s.e_task[-1] + s.e_null[-1]),
                      "error_max_deg": float(np.degrees(np.abs(s.e).max())),
                      "v_ratio": float((np.abs(s.dq) / v_max).max()), "a0": s.xdd[win].mean(axis=0).tolist(),
                      "active": float(s.active.mean())}
    print("drill short:", json.dumps(out), "newton", a_newton.tolist())
    for v in out.values():
        assert v["v_ratio"] <= 1.0 + 1e-3
    osc, dcts, mt, md, ext = (out[k] for k in ("osc", "dcts", "qp_mt", "qp_md", "dcts_ext"))
    assert osc["dx_mm"] > 10.0 and mt["dx_mm"] > 10.0
    assert md["a0"][0] < 0.0  # QP-MD first accelerates the tool against the push (Fig. 6.4(a))
    assert md["kinetic_j"] > 5.0 * osc["kinetic_j"]
    assert osc["active"] == 0.0 and dcts["active"] == 0.0
    assert np.allclose(series["dcts"].x, series["osc"].x, atol=1e-5)
    # Without τ_ext the push turns the tool alike for every solver (thesis: "lose its desired
    # orientation", similar task errors); with it the rows hold the orientation (eq. 2.9, Λ_d = I).
    assert osc["error_max_deg"] > 3.0 and md["error_max_deg"] > 3.0
    assert ext["error_max_deg"] < 0.2
    assert np.allclose(ext["a0"], a_newton, rtol=0.0, atol=0.1 * np.linalg.norm(a_newton))


TAU_TOL = 0.05
"""Margin on the 100 Nm of the true motor torque [Nm]: it carries the simulator's own gravity
compensation, which differs from the controller model's by a few mNm (measured up to 9 mNm)."""


def test_octagon_short(tmp_path: Path) -> None:
    """The first 2 s of the star (Fig. 6.5-6.8): the projector with naive ±100 Nm clipping exceeds a
    Table 6.1 velocity limit (first at 1.55 s in the full run), DCTS keeps every joint position,
    velocity and torque limit; both keep to the path."""
    cfg, _ = load_scenario(SCEN / "ch6_octagon.yaml")
    jl = cfg.controller.constraints[0]
    v_max = np.array(jl.velocity_max)  # type: ignore[union-attr]
    q_min, q_max = np.array(jl.position_min), np.array(jl.position_max)  # type: ignore[union-attr]
    pts = star_path(cfg)
    out = {}
    for label, solver in (("projector_clip", {"kind": "augmented", "torque_clip": 100.0}),
                          ("dcts", {"kind": "dcts", "torque_max": 100.0})):
        report, s = _run("ch6_octagon.yaml", tmp_path / label, solver, duration=2.0)
        assert report["ok"]
        excess = np.maximum(s.q - q_max, q_min - s.q)
        out[label] = {
            "v": float((np.abs(s.dq) / v_max).max()),
            "tau": float(np.abs(s.tau).max()),
            # The start lies beyond the limits of joints 2 and 6: no joint may go further out.
            "q_further": float((excess - excess[0].clip(min=0.0)).max()),
            "path_mm": 1e3 * float(path_distance(s.x, pts).mean()),
        }
    print("octagon short:", json.dumps(out))
    clip, dcts = out["projector_clip"], out["dcts"]
    assert clip["v"] > 1.01  # the clipped repulsion no longer holds the velocity box
    assert clip["tau"] <= 100.0 + TAU_TOL
    assert dcts["v"] <= 1.0 + 1e-3
    assert dcts["tau"] <= 100.0 + TAU_TOL
    assert dcts["q_further"] <= 1e-3 and clip["q_further"] <= 1e-3
    assert dcts["path_mm"] < 5.0 and clip["path_mm"] < 5.0


def test_path_distance_against_points() -> None:
    """Distance to a polyline: on a vertex 0, beside a segment its perpendicular offset."""
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    x = np.array([[0.5, 0.2, 0.0], [1.0, 1.0, 0.0], [2.0, 0.5, 0.0], [-1.0, 0.0, 0.0]])
    assert np.allclose(path_distance(x, pts), [0.2, 0.0, 1.0, 1.0])


def test_robot_config_loads() -> None:
    """The scenarios' robot loads (shared sanity check of the paths used here)."""
    assert load_robot_config(ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml").name == "iiwa14"


@pytest.mark.long
@pytest.mark.parametrize("name", ["rotation", "drill", "payload", "octagon"])
def test_full_studies(tmp_path: Path, name: str) -> None:
    """The full ch. 6 studies: figures and summaries, with the orderings above on the full runs."""
    run_study(STUD / f"ch6_{name}.yaml", tmp_path)
    summ = json.loads((tmp_path / f"ch6_summary_{name}.json").read_text())
    print(name, json.dumps(summ, default=float))
    if name == "rotation":
        ratio = summ["acceleration_energy_ratio_to_osc"]
        assert ratio["qp_md"] > 8.0 and ratio["dcts"] == pytest.approx(1.0, rel=1e-3)
        assert 40.0 < ratio["qp_md_b"] < 60.0
        assert summ["osc"]["null_kinetic_max_j"] < 1e-2 * summ["qp_mt"]["null_kinetic_max_j"]
    elif name == "drill":
        for label in ("osc", "dcts", "qp_mt", "qp_md", "dcts_ext", "qp_mt_ext", "qp_md_ext"):
            run = summ[label]
            assert run["ok"] and run["first_stop_or_reject"] is None
            assert max(run["velocity_ratio_max"]) <= 1.0 + 1e-3
            assert max(run["torque_ratio_max"]) <= 1.0 and run["position_range_margin_min_rad"] > 0.0
        assert summ["osc"]["dx_push_end_m"] > 0.05 and summ["qp_mt"]["dx_push_end_m"] > 0.05
        assert summ["qp_md"]["dx_push_end_m"] < 0.0
        assert summ["qp_md"]["kinetic_at_push_end_j"] > 5.0 * summ["osc"]["kinetic_at_push_end_j"]
        assert summ["qp_md"]["acceleration_energy_mean"] > 2.0 * summ["osc"]["acceleration_energy_mean"]
    elif name == "payload":
        assert summ["osc"]["vertical"] == "down" and summ["dcts"]["vertical"] == "down"
        assert summ["qp_md"]["vertical"] == "up"
    elif name == "octagon":
        dc, clip, free = summ["dcts"], summ["projector_clip"], summ["projector"]
        assert max(dc["torque_ratio_max"]) <= 1.0 + TAU_TOL / 100.0
        assert max(dc["velocity_ratio_max"]) <= 1.0 + 1e-3
        assert dc["position_excess_after_start_max_rad"] <= 1e-3
        assert max(clip["velocity_ratio_max"]) > 1.01 and clip["velocity_over_limit_s"] > 0.0
        assert max(clip["torque_ratio_max"]) <= 1.0 + TAU_TOL / 100.0
        assert max(free["torque_ratio_max"]) > 1.0  # without clipping the star needs more than 100 Nm
        # The acceleration error grows only where DCTS scales the task (thesis 6.2.1).
        assert dc["acceleration_error_mean_unscaled_m_s2"] < clip["acceleration_error_mean_m_s2"]
