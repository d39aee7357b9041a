"""Helpers of the two-iiwa cell tests (thesis 4.6.3): run the cell's processes, evaluate the run."""

from __future__ import annotations

import json
import math
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from cell_helpers import client, free_port, processes, wait_for

from geometry.distance import SceneConfig
from service.config.base import load_yaml_model
from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "configs/cells/two_iiwa.yaml"
SCENE = ROOT / "configs/cells/two_iiwa/scene.yaml"


def write_two_cell(folder: Path) -> Path:
    """The two-iiwa cell on fresh loopback ports (absolute paths)."""
    cell = yaml.safe_load(CELL.read_text(encoding="utf-8"))
    for r in cell["robots"]:
        r["scenario"] = str(CELL.parent / r["scenario"])
        r["driver"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
        r["controller"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    cell["geometry"]["scene"] = str(CELL.parent / cell["geometry"]["scene"])
    cell["geometry"]["process"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    cell["monitor"]["process"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return path


@dataclass
class TwoRun:
    """Recorded series of both robots and the processes' summaries."""

    r1: Any
    r2: Any
    controller1: dict[str, Any]
    geometry: dict[str, Any]
    compute_us: Any


def run_two(folder: Path, cycles: int, *, kill_geometry_after: int | None = None) -> TwoRun:
    """Run the cell for ``cycles`` commanding cycles; optionally SIGKILL the geometry process
    once robot 1's controller has computed ``kill_geometry_after`` commanding cycles."""
    cell = write_two_cell(folder)
    with processes() as start:
        drivers = [start(f"{r}.driver", ["driver", str(cell), "--robot", r, "--cycles", str(cycles),
                                         "--record", str(folder / f"{r}.npz")], folder) for r in ("r1", "r2")]
        geo = start("geometry", ["geometry", str(cell), "--summary", str(folder / "geometry.json"),
                                 "--compute-log", str(folder / "geometry_us.npy")], folder)
        ctl = [start(f"{r}.controller", ["controller", str(cell), "--robot", r, "--summary",
                                         str(folder / f"{r}.controller.json")], folder) for r in ("r1", "r2")]
        if kill_geometry_after is not None:
            from service.bus.presence import query_status

            data = yaml.safe_load(cell.read_text(encoding="utf-8"))
            ep = data["robots"][0]["controller"]["listen"][0]
            with client(ep) as s:
                def far() -> bool:
                    st = query_status(s, "two/r1/controller/status", timeout=0.5)
                    return any(v.get("commanding_cycles", 0) >= kill_geometry_after for v in st.values())
                assert wait_for(far, timeout=120, period=0.002), ctl[0].log()
            geo.signal(signal.SIGKILL)
        for d in drivers:
            assert d.wait(timeout=300) == 0, d.log()
        for c in ctl:
            c.stop()
        if kill_geometry_after is None:
            assert geo.stop() == 0, geo.log()
    geometry = {} if kill_geometry_after is not None else json.loads((folder / "geometry.json").read_text())
    us = None if kill_geometry_after is not None else np.load(folder / "geometry_us.npy")
    return TwoRun(np.load(folder / "r1.npz"), np.load(folder / "r2.npz"),
                  json.loads((folder / "r1.controller.json").read_text()), geometry, us)


def distances(run: TwoRun) -> tuple[Any, tuple[str, ...], Any]:
    """True distances of robot 1's rows along the run (from the true joint positions).

    Returns:
        ``(t (k,), row names, distance (k, m))``; out-of-range rows are ``inf``.
    """
    cfg = load_yaml_model(SCENE, SceneConfig).model_copy(update={"cutoff": math.inf})
    scene = cfg.build()
    rc = load_robot_config(ROOT / "configs/robots/iiwa14/robot.yaml")
    m1 = RobotModel(rc, frames=scene.frames("r1"))
    m2 = RobotModel(rc, frames=scene.frames("r2"))
    k = min(len(run.r1["t"]), len(run.r2["t"]))
    names = scene.pair_names("r1")
    d = np.full((k, len(names)), np.inf)
    z = np.zeros(7)
    for i in range(k):
        s1 = m1.update(run.r1["truth/q"][i], z, 0.0)
        scene.update({"r1": s1, "r2": m2.update(run.r2["truth/q"][i], z, 0.0)})
        for j, cp in enumerate(scene.critical_points("r1")):
            if cp is not None:
                d[i, j] = cp.distance
    return run.r1["t"][:k], names, d


def per_link_minimum(names: tuple[str, ...], d: Any) -> dict[str, float]:
    """Smallest distance of each of robot 1's links to robot 2 [m]."""
    out: dict[str, float] = {}
    for j, n in enumerate(names):
        link = n.split("/")[0]
        out[link] = min(out.get(link, math.inf), float(d[:, j].min()))
    return out
