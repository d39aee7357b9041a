"""Model-error study: worst limit violations when the simulated robot is not the controller's model.

The studies ``configs/studies/model_error_{ch3,ch4,ch6}.yaml`` rerun scenarios of the framework
core (ch. 3-4) and of DCTS (ch. 6) with the simulated LBR differing from the URDF the controller
uses: link masses and inertias ±10 %, an unknown 2 kg payload on the flange, joint friction, sensor
noise, and all of these together. Run labels are ``<scenario>.<case>``.

`model_error_table` (study figure function) takes every run's ground-truth ``limits`` section
(`service.scenario.evaluation.summarize`) and writes ``<study>.{json,md}`` and ``<study>.png``: per run
the worst excess of

- joint positions beyond the configured joint limits and the hardware limits, as a fraction of the
  joint's range [%], counted beyond the excess the run *starts* with (ch. 6 octagon: the thesis's
  q_ini lies 2.5° beyond the Table 6.1 limits of joints 2 and 6; the limits can only push such a
  joint back, so only a growth of its excess is a violation);
- joint velocities beyond the velocity limits the controller is given (the scenario's joint
  limits; the hardware limits where a scenario has none), as a fraction of the limit [%]. The
  excess over the LBR iiwa 14's hardware velocities (85/85/100/75/130/135/135 °/s) is reported
  beside it (`Violations.hardware_velocity_pct`) and not counted: the thesis's Tables 4.1 and 6.1
  allow up to 130 °/s on joint 4 and 180 °/s on joints 6-7, above the iiwa 14's;
- Cartesian walls: crossing [mm], and as a fraction of the arm's reach `REACH` [%];
- rotational limits (cone, plane): excess [deg];
- Cartesian and rotational velocities beyond their limits, as a fraction of the limit [%];

beside the thesis's real-robot figures `THESIS` (sec. 4.7: "never exceeded by more than 1 % in
position, 2 deg in orientation and 2 % in velocity during pHRI").
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from drivers.mujoco_fri.config import PayloadConfig
from service.config.robot import JointLimits
from service.config.scenario import ScenarioConfig
from service.constraints.cartesian_wall import CartesianWallConfig
from service.constraints.joint_limits import JointLimitsConfig
from service.constraints.rotational_cone import RotationalConeConfig
from service.constraints.rotational_plane import RotationalPlaneConfig
from service.errors import PhriError
from service.scenario.study import StudyResult

THESIS = {"position_pct": 1.0, "orientation_deg": 2.0, "velocity_pct": 2.0}
"""The thesis's real-robot figures (sec. 4.7): position [% of range], orientation [deg], velocity [%]."""

REACH = 0.82
"""Reach of the LBR iiwa 14 R820 [m]: a Cartesian wall crossing as a percentage is relative to it."""

CASES = {
    "nominal": "the simulated robot is the controller's model",
    "mass_p10": "link masses and inertias +10 %",
    "mass_m10": "link masses and inertias -10 %",
    "payload_2kg": "unknown 2 kg payload on the flange",
    "friction": "dry joint friction 0.4-2 Nm, damping 0.1 Nm s/rad",
    "noise": "encoder noise 5 µrad, torque noise 0.2 Nm",
    "combined": "+10 %, payload, friction and noise together",
}
"""Case name -> what differs from the controller's model (the label's part after the dot)."""


@dataclass(frozen=True, slots=True)
class Violations:
    """Worst limit violations of one run (ground truth; 0 where a limit was never exceeded).

    Attributes:
        scenario: Scenario part of the run label.
        case: Model-error case (the label's part after the dot).
        joint_position_pct: Joint position excess [% of the joint's range] (configured and hardware
            limits).
        joint_velocity_pct: Joint velocity excess over the limits the controller is given (the
            scenario's joint limits, the hardware limits where it has none) [% of the limit].
        wall_mm: Largest Cartesian wall crossing [mm] (NaN: the scenario has no wall).
        wall_pct: The same as a percentage of `REACH` (NaN: no wall).
        rotation_deg: Largest rotational-limit excess [deg] (NaN: no rotational limit).
        cartesian_velocity_pct: Velocity excess of wall and rotational rows [% of the limit]
            (NaN: none of them).
        stops: Constraint-conflict stops of the solver.
        solver_failures: Cycles the solver failed.
        ok: The run completed (the session stayed active).
        hardware_velocity_pct: Joint velocity excess over the robot's hardware velocity limits
            [% of the limit] (informative: not part of `meets`).
        start_position_pct: Joint position excess the run starts with [% of the range] (not
            counted in `joint_position_pct`; NaN: the series was not available).
    """

    scenario: str
    case: str
    joint_position_pct: float
    joint_velocity_pct: float
    wall_mm: float
    wall_pct: float
    rotation_deg: float
    cartesian_velocity_pct: float
    stops: int
    solver_failures: int
    ok: bool
    hardware_velocity_pct: float = math.nan
    start_position_pct: float = math.nan

    @property
    def position_pct(self) -> float:
        """Worst position excess [%]: joints (of their range) and walls (of the reach)."""
        return _nanmax([self.joint_position_pct, self.wall_pct])

    @property
    def velocity_pct(self) -> float:
        """Worst velocity excess [% of the limit] over joints and Cartesian/rotational rows."""
        return _nanmax([self.joint_velocity_pct, self.cartesian_velocity_pct])

    def meets(self) -> dict[str, bool]:
        """Whether each of `THESIS`'s figures holds (a limit kind the scenario lacks holds)."""
        rot = 0.0 if math.isnan(self.rotation_deg) else self.rotation_deg
        return {
            "position": self.position_pct <= THESIS["position_pct"],
            "orientation": rot <= THESIS["orientation_deg"],
            "velocity": self.velocity_pct <= THESIS["velocity_pct"],
        }


def _nanmax(values: Iterable[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return max(finite) if finite else math.nan


def split_label(label: str) -> tuple[str, str]:
    """``"<scenario>.<case>"`` -> ``(scenario, case)``.

    Raises:
        PhriError: The label has no ``.`` or an unknown case.
    """
    scenario, dot, case = label.rpartition(".")
    if not dot or case not in CASES:
        raise PhriError(f"run label {label!r}: expected '<scenario>.<case>' with a case of {sorted(CASES)}")
    return scenario, case


def excess_after_start(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """Joint position excess beyond the start's, and the start's, as fractions of the range.

    Args:
        q: Joint positions [rad], shape (T, n) (row 0: the start).
        lo: Lower limits [rad], shape (n,).
        hi: Upper limits [rad], shape (n,).

    Returns:
        ``(max over t, j of max(0, e_j(t) - e_j(0)), max_j e_j(0))`` with
        ``e_j = max(0, q_j - hi_j, lo_j - q_j) / (hi_j - lo_j)``.

    Raises:
        PhriError: Shapes do not match.
    """
    q = np.asarray(q, dtype=float)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if q.ndim != 2 or q.shape[0] == 0 or lo.shape != (q.shape[1],) or hi.shape != lo.shape:
        raise PhriError(f"excess_after_start: expected q (T>0, n) and limits (n,), got q {q.shape}, "
                        f"lo {lo.shape}, hi {hi.shape}")
    e = np.maximum(np.maximum(q - hi, lo - q), 0.0) / (hi - lo)
    return float(np.maximum(e - e[0], 0.0).max()), float(e[0].max())


def violations(label: str, cfg: ScenarioConfig, report: dict[str, Any], *,
               q: np.ndarray | None = None, hardware: JointLimits | None = None) -> Violations:
    """The worst violations of one run from its report's ``limits`` section.

    Args:
        label: Run label ``<scenario>.<case>``.
        cfg: The scenario as run (its constraints say which limit each section is).
        report: The run's report (``report.json``).
        q: The run's true joint positions [rad], shape (T, n) (``truth/q`` of its series): the
            joint position excess is then counted beyond the start's (`excess_after_start`);
            None: the report's maxima as they are.
        hardware: The robot's hardware limits (needed with ``q``).

    Raises:
        PhriError: ``q`` without ``hardware``.
    """
    scenario, case = split_label(label)
    limits = report["limits"]
    hw = limits["hardware"]
    joint_pos = [hw["position_max_violation_rel"]]
    hw_vel = float(hw["velocity_max_violation_rel"])
    joint_vel: list[float] = []
    walls: list[float] = []
    rots: list[float] = []
    cart_vel: list[float] = []
    ranges: list[tuple[np.ndarray, np.ndarray]] = []
    if q is not None:
        if hardware is None:
            raise PhriError("violations: the hardware limits are needed with the joint series q")
        ranges.append((np.array(hardware.position_min), np.array(hardware.position_max)))
    for c in cfg.controller.constraints:
        m = limits[c.name]
        if isinstance(c, JointLimitsConfig):
            joint_pos.append(m["position_max_violation_rel"])
            joint_vel.append(m["velocity_max_violation_rel"])
            ranges.append((np.array(c.position_min), np.array(c.position_max)))
        elif isinstance(c, CartesianWallConfig):
            walls.append(m["position_max_violation"])
            cart_vel.append(m["velocity_max_violation_rel"])
        elif isinstance(c, RotationalConeConfig | RotationalPlaneConfig):
            rots.append(m["position_max_violation"])
            cart_vel.append(m["velocity_max_violation_rel"])
    start = math.nan
    if q is not None:
        pairs = [excess_after_start(q, lo, hi) for lo, hi in ranges]
        joint_pos = [p[0] for p in pairs]
        start = 100.0 * max(p[1] for p in pairs)
    wall = max(walls) if walls else math.nan
    events = report.get("events", [])
    return Violations(
        scenario=scenario,
        case=case,
        joint_position_pct=100.0 * max(joint_pos),
        joint_velocity_pct=100.0 * (max(joint_vel) if joint_vel else hw_vel),
        wall_mm=1e3 * wall,
        wall_pct=100.0 * wall / REACH,
        rotation_deg=math.degrees(max(rots)) if rots else math.nan,
        cartesian_velocity_pct=100.0 * max(cart_vel) if cart_vel else math.nan,
        stops=sum(1 for e in events if "stop:" in str(e.get("detail", ""))),
        solver_failures=int(report["controller"]["solver_failures"]),
        ok=bool(report["ok"]),
        hardware_velocity_pct=100.0 * hw_vel,
        start_position_pct=start,
    )


def study_violations(study: StudyResult) -> list[Violations]:
    """`violations` of every run of a model-error study (in study order)."""
    from service.config.scenario import load_scenario

    out = []
    for entry in study.entries:
        run = next(r for r in study.config.runs if r.label == entry.label)
        overrides = dict(run.overrides)
        if run.seeds is not None:
            overrides["seed"] = entry.seed
        cfg, robot = load_scenario(run.scenario, overrides)
        q = entry.recording()["truth/q"]
        out.append(violations(entry.label, cfg, entry.report, q=q, hardware=robot.limits))
    return out


def rows_from_runs(study_path: Path, runs_dir: Path) -> list[Violations]:
    """`violations` of every finished run of a study from its run folders (no rerun).

    Reads ``runs_dir/<label>/report.json`` and ``series.npz``; runs without a report are left
    out (a study that did not finish).
    """
    from service.config.base import load_yaml_model
    from service.config.scenario import load_scenario
    from service.scenario.study import StudyConfig

    cfg = load_yaml_model(Path(study_path), StudyConfig)
    out = []
    for run in cfg.runs:
        if run.seeds is not None:
            raise PhriError(f"{study_path}: run {run.label!r} has seeds; model-error runs have none")
        sub = Path(runs_dir) / run.label
        if not (sub / "report.json").exists():
            continue
        scen, robot = load_scenario(run.scenario, dict(run.overrides))
        report = json.loads((sub / "report.json").read_text())
        with np.load(sub / "series.npz", allow_pickle=False) as data:
            q = np.array(data["truth/q"])
        out.append(violations(run.label, scen, report, q=q, hardware=robot.limits))
    return out


def worst_by_case(rows: Sequence[Violations]) -> dict[str, dict[str, float]]:
    """Per case the worst position [%], orientation [deg] and velocity [%] over every scenario.

    Also the largest increase of each over the same scenario's ``nominal`` run (``*_increase``;
    NaN without a nominal run): what the model error adds to what the scenario does anyway.
    """
    nominal = {r.scenario: r for r in rows if r.case == "nominal"}

    def increase(r: Violations, key: str) -> float:
        n = nominal.get(r.scenario)
        if n is None:
            return math.nan
        a, b = getattr(r, key), getattr(n, key)
        a = 0.0 if math.isnan(a) else a
        b = 0.0 if math.isnan(b) else b
        return a - b

    out: dict[str, dict[str, float]] = {}
    for case in CASES:
        group = [r for r in rows if r.case == case]
        if not group:
            continue
        out[case] = {
            "position_pct": _nanmax(r.position_pct for r in group),
            "orientation_deg": _nanmax(r.rotation_deg for r in group),
            "velocity_pct": _nanmax(r.velocity_pct for r in group),
            "position_pct_increase": _nanmax(increase(r, "position_pct") for r in group),
            "orientation_deg_increase": _nanmax(increase(r, "rotation_deg") for r in group),
            "velocity_pct_increase": _nanmax(increase(r, "velocity_pct") for r in group),
            "runs": float(len(group)),
            "runs_not_ok": float(sum(not r.ok for r in group)),
        }
    return out


def _f(v: float, digits: int = 3) -> str:
    return "-" if math.isnan(v) else f"{v:.{digits}f}"


def markdown(name: str, rows: Sequence[Violations]) -> str:
    """The markdown tables: every run, then the worst per case beside the thesis's figures."""
    md = [f"# {name}: worst limit violations with model error (ground truth)\n",
          "| scenario | case | joint pos [% range] | joint vel [%] | wall [mm] | wall [% reach] "
          "| rotation [deg] | Cart./rot. vel [%] | stops | ok | thesis met (pos/ori/vel) "
          "| start beyond limit [% range] | hardware vel [%] |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        m = r.meets()
        met = "/".join("yes" if m[k] else "NO" for k in ("position", "orientation", "velocity"))
        md.append(f"| {r.scenario} | {r.case} | {_f(r.joint_position_pct)} | {_f(r.joint_velocity_pct)} "
                  f"| {_f(r.wall_mm)} | {_f(r.wall_pct)} | {_f(r.rotation_deg)} "
                  f"| {_f(r.cartesian_velocity_pct)} | {r.stops} | {'yes' if r.ok else 'NO'} | {met} "
                  f"| {_f(r.start_position_pct)} | {_f(r.hardware_velocity_pct)} |")
    md += ["", "Worst over the scenarios per case, beside the thesis's real-robot figures "
           f"(position <= {THESIS['position_pct']:g} %, orientation <= {THESIS['orientation_deg']:g} deg, "
           f"velocity <= {THESIS['velocity_pct']:g} %):", "",
           "| case | what differs | position [%] | orientation [deg] | velocity [%] "
           "| increase over nominal (pos % / ori deg / vel %) | runs not ok |",
           "|---|---|---|---|---|---|---|"]
    for case, w in worst_by_case(rows).items():
        inc = (f"{_f(w['position_pct_increase'])} / {_f(w['orientation_deg_increase'])} / "
               f"{_f(w['velocity_pct_increase'])}")
        md.append(f"| {case} | {CASES[case]} | {_f(w['position_pct'])} | {_f(w['orientation_deg'])} "
                  f"| {_f(w['velocity_pct'])} | {inc} | {int(w['runs_not_ok'])} of {int(w['runs'])} |")
    md.append(f"| thesis (real LBR) | | {THESIS['position_pct']:g} | {THESIS['orientation_deg']:g} "
              f"| {THESIS['velocity_pct']:g} | | |")
    return "\n".join(md) + "\n"


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def table_data(name: str, rows: Sequence[Violations]) -> dict[str, Any]:
    """The JSON form of the table (NaN -> null)."""
    data: dict[str, Any] = _jsonable({
        "study": name,
        "thesis": THESIS,
        "reach_m": REACH,
        "runs": [{**asdict(r), "position_pct": r.position_pct, "velocity_pct": r.velocity_pct,
                  "meets_thesis": r.meets()} for r in rows],
        "worst_by_case": worst_by_case(rows),
    })
    return data


def _figure(name: str, rows: Sequence[Violations], path: Path) -> Path:
    worst = worst_by_case(rows)
    cases = list(worst)
    keys = [("position_pct", "position excess [%]"), ("orientation_deg", "orientation excess [deg]"),
            ("velocity_pct", "velocity excess [%]")]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    x = np.arange(len(cases))
    for ax, (key, title) in zip(axes, keys, strict=True):
        vals = [0.0 if math.isnan(worst[c][key]) else worst[c][key] for c in cases]
        ax.bar(x, vals, color="tab:blue")
        ax.axhline(THESIS[key], color="tab:red", ls="--", label="thesis, real LBR")
        ax.set_xticks(x, cases, rotation=35, ha="right")
        ax.set_title(title)
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(f"{name}: worst violation over the scenarios per model-error case")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_table(name: str, rows: Sequence[Violations], out_dir: Path) -> list[Path]:
    """Write ``<name>.json``, ``<name>.md`` and ``<name>.png`` into ``out_dir``; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / f"{name}.json"
    js.write_text(json.dumps(table_data(name, rows), indent=2))
    md = out_dir / f"{name}.md"
    md.write_text(markdown(name, rows))
    return [js, md, _figure(name, rows, out_dir / f"{name}.png")]


def model_error_table(study: StudyResult, out_dir: Path) -> list[Path]:
    """Study figure function: the worst-violation table of a model-error study."""
    rows = study_violations(study)
    if not rows:
        raise PhriError(f"study {study.config.name!r}: no runs")
    return write_table(study.config.name, rows, Path(out_dir))


def load_rows(path: Path) -> list[Violations]:
    """The rows of a ``<study>.json`` written by `write_table` (null -> NaN)."""
    data = json.loads(Path(path).read_text())
    fields = Violations.__dataclass_fields__
    rows = []
    for r in data["runs"]:
        kw: dict[str, Any] = {k: (math.nan if r[k] is None else r[k]) for k in fields if k in r}
        rows.append(Violations(**kw))
    return rows


PAYLOAD = {"body": "flange", "mass": 2.0, "com": [0.0, 0.0, 0.05], "inertia": [0.003, 0.003, 0.002]}
"""The studies' unknown payload (``payload_2kg``): 2 kg at 5 cm beyond the flange."""

IDENTIFIED_PAYLOAD_RUNS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("ch4_roof.payload_2kg", "ch4_elbow_roof.yaml", {}),
    ("ch6_rotation_dcts.payload_2kg", "ch6_rotation.yaml", {"controller.solver": {"kind": "dcts"}}),
)
"""The payload runs that fail with the payload unknown, rerun by `check_identified_payload`."""


def identified_payload_robot(robot_yaml: Path, payload: PayloadConfig, out_dir: Path) -> Path:
    """A copy of a robot whose URDF carries ``payload`` as a fixed link: the payload identified exactly.

    Both the simulated robot (its gravity compensation) and the controller's model then know it.
    Writes ``out_dir/robot.yaml`` and the URDF beside it.

    Args:
        robot_yaml: The robot's ``robot.yaml``.
        payload: The payload (``body``: a URDF link or a frame role of the robot).
        out_dir: Output folder (created).

    Returns:
        The new ``robot.yaml``.

    Raises:
        PhriError: The payload's body is not a link of the URDF.
    """
    import xml.etree.ElementTree as ET

    import yaml

    from service.config.robot import load_robot_config

    robot = load_robot_config(Path(robot_yaml))
    tree = ET.parse(robot.urdf)
    root = tree.getroot()
    body = robot.frames.get(payload.body, payload.body)
    if root.find(f"link[@name='{body}']") is None:
        raise PhriError(f"payload body {payload.body!r}: expected a link of {robot.urdf.name}, "
                        f"got none named {body!r}")
    ixx, iyy, izz = payload.inertia[:3]
    ixy, ixz, iyz = payload.inertia[3:] if len(payload.inertia) == 6 else (0.0, 0.0, 0.0)
    joint = ET.SubElement(root, "joint", name="identified_payload_joint", type="fixed")
    ET.SubElement(joint, "parent", link=body)
    ET.SubElement(joint, "child", link="identified_payload")
    ET.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in payload.com), rpy="0 0 0")
    link = ET.SubElement(root, "link", name="identified_payload")
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(float(payload.mass)))
    ET.SubElement(inertial, "inertia", ixx=repr(ixx), ixy=repr(ixy), ixz=repr(ixz), iyy=repr(iyy),
                  iyz=repr(iyz), izz=repr(izz))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    urdf = out / f"{robot.urdf.stem}_identified_payload.urdf"
    tree.write(urdf, encoding="unicode")
    data = yaml.safe_load(Path(robot_yaml).read_text())
    data["urdf"] = urdf.name
    path = out / "robot.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def check_identified_payload(out_dir: Path) -> list[Violations]:
    """The failing payload runs (`IDENTIFIED_PAYLOAD_RUNS`) with the payload identified exactly.

    Not part of the studies: what an identified payload would give. Each run is the study's
    ``payload_2kg`` run with the robot of `identified_payload_robot` (the payload in the URDF of
    both the simulation and the controller, so no ``sim.payload``).
    """
    from service.config.scenario import load_scenario
    from service.scenario.runner import run_scenario

    root = Path(__file__).resolve().parents[3] / "configs"
    robot_yaml = identified_payload_robot(root / "robots" / "iiwa14" / "robot.yaml",
                                          PayloadConfig(**PAYLOAD), Path(out_dir) / "robot")
    rows = []
    for label, scenario, overrides in IDENTIFIED_PAYLOAD_RUNS:
        cfg, robot = load_scenario(root / "scenarios" / scenario, {"robot": str(robot_yaml), **overrides})
        result = run_scenario(cfg, robot, Path(out_dir) / label, progress=False, figures=False)
        with np.load(result.series_path, allow_pickle=False) as data:
            q = np.array(data["truth/q"])
        rows.append(violations(label, cfg, result.report, q=q, hardware=robot.limits))
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m service.scenario.thesis.model_error OUT NAME SOURCE...``: one combined table.

    ``... --identified-payload OUT_DIR`` runs `check_identified_payload` and prints its table.

    Each SOURCE is a table ``<study>.json`` written by `write_table`, or ``STUDY.yaml:RUNS_DIR``:
    the study's finished runs in ``RUNS_DIR`` evaluated afresh (`rows_from_runs`).
    """
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) == 2 and args[0] == "--identified-payload":
        print(markdown("identified payload", check_identified_payload(Path(args[1]))))
        return 0
    if len(args) < 3:
        print("usage: python -m service.scenario.thesis.model_error OUT_DIR NAME "
              "(STUDY.json | STUDY.yaml:RUNS_DIR)...", file=sys.stderr)
        return 2
    out, name = Path(args[0]), args[1]
    rows: list[Violations] = []
    for src in args[2:]:
        study, sep, runs = src.partition(":")
        rows += rows_from_runs(Path(study), Path(runs)) if sep else load_rows(Path(src))
    for p in write_table(name, rows, out):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
