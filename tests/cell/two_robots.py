"""Helpers of the two-iiwa cell tests (thesis 4.6.3): run the cell's processes, evaluate the run.

End of a run: robot 1 (the avoiding robot, the one evaluated) runs ``cycles`` commanding cycles;
robot 2 (the obstacle) is given more, so that it is still moving when robot 1's driver ends and
none of robot 1's cycles waits for a robot whose processes are shutting down. Once robot 1's
driver has ended, the other processes are stopped (robot 2's driver saves its recording on
SIGTERM). The recordings are matched by robot time (the drivers' clocks agree in lockstep).

While the geometry process is down nothing keeps the two drivers in step (it is the lockstep
barrier between them), so after a restart their clocks differ; until the robot behind has caught
up (the geometry process answers only the robots behind, see `geometry.node`) the rows are judged
against the state of robot 2 that was current when robot 1 stepped (``TwoRun.r2_wall``), which
is the pairing the geometry process sees.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from cell_helpers import Proc, client, free_port, processes, wait_for

from geometry.distance import SceneConfig
from service.config.base import load_yaml_model
from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "configs/cells/two_iiwa.yaml"
SCENE = ROOT / "configs/cells/two_iiwa/scene.yaml"
ROBOT = ROOT / "configs/robots/iiwa14/robot.yaml"
D_S = 0.04
"""Safe distance of robot 1's obstacle constraint [m] (configs/cells/two_iiwa/r1.yaml)."""
V_MAX = 0.4
"""Largest relative approach speed of robot 1's obstacle constraint [m/s]."""
MAX_AGE = 0.005
"""Age of critical points beyond which robot 1 holds its rows [s]."""
BRAKE_AFTER = 0.1
"""Held for longer than this, robot 1 stops [s]."""
_OBSTACLE_MARGIN = 1500
"""Commanding cycles robot 2 runs beyond robot 1's."""


def write_two_cell(folder: Path, *, r1_scenario: Path | None = None, mode: str = "lockstep") -> Path:
    """The two-iiwa cell on fresh loopback ports (absolute paths); optionally another scenario of
    r1 or another timing mode."""
    cell = yaml.safe_load(CELL.read_text(encoding="utf-8"))
    cell["timing"]["mode"] = mode
    for r in cell["robots"]:
        r["scenario"] = str(CELL.parent / r["scenario"])
        r["driver"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
        r["controller"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    if r1_scenario is not None:
        cell["robots"][0]["scenario"] = str(r1_scenario)
    cell["geometry"]["scene"] = str(CELL.parent / cell["geometry"]["scene"])
    cell["geometry"]["process"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    cell["monitor"]["process"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return path


@dataclass
class TwoRun:
    """Recorded series of both robots (matched by robot time) and the processes' summaries.

    Attributes:
        r1: Robot 1's recording (``dict`` of arrays, its commanding cycles).
        r2: Robot 2's recording, the rows at the same robot times as ``r1``'s.
        r2_wall: Robot 2's recording, the newest row at the wall time of each of ``r1``'s rows.
        controller1: Robot 1's controller summary.
        geometry: The (last) geometry process's summary (``{}`` if it was killed).
        compute_us: Its compute time per cycle [µs] (``None`` if it was killed).
    """

    r1: dict[str, Any]
    r2: dict[str, Any]
    r2_wall: dict[str, Any]
    controller1: dict[str, Any]
    geometry: dict[str, Any]
    compute_us: Any


class StandbyGeometry(Proc):
    """A geometry process started ahead, loaded and warmed up, that joins the bus on `go`.

    A restarted geometry process needs seconds to import and load; a lockstep cell without it
    runs hundreds of cycles per second, so a plain restart would join long after the scenario.
    This one joins within a millisecond of `go`, as a process restarted by a supervisor would
    once loaded.
    """

    def __init__(self, name: str, cell: Path, log_dir: Path, *, summary: Path, compute_log: Path) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = self.log_path.open("ab")
        self.ready = log_dir / f"{name}.ready"
        self.go_file = log_dir / f"{name}.go"
        self.p = subprocess.Popen([sys.executable, __file__, "standby-geometry", str(cell), str(self.ready),
                                   str(self.go_file), str(summary), str(compute_log)],
                                  stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)

    def go(self) -> None:
        """Join the bus now (waits until the process is loaded)."""
        assert wait_for(self.ready.exists, timeout=120, period=0.01), self.log()
        self.go_file.touch()


def _standby_geometry(cell: str, ready: str, go: str, summary: str, compute_log: str) -> int:
    import logging

    from geometry.node import GeometryNode
    from service.config.cell import load_cell
    from service.nodes.process import StopFlag

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    stop = StopFlag()
    node = GeometryNode(load_cell(cell), summary=Path(summary), compute_log=Path(compute_log))
    node._warm_up()
    Path(ready).touch()
    while not Path(go).exists():
        if stop:
            return 0
        time.sleep(0.0005)
    return node.run(stop)


def _fresh_cycles(session: Any) -> int | None:
    """Robot 1's commanding cycles once its controller reports fresh critical points after a
    stale phase (None before)."""
    from service.bus.presence import query_status

    for v in query_status(session, "two/r1/controller/status", timeout=0.5).values():
        events = (v.get("geometry") or {}).get("events", [])
        if any(" stale " in e for e in events) and " fresh " in events[-1]:
            return int(v.get("commanding_cycles", 0))
    return None


def _matched(a: Any, b: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """Rows of both recordings at the robot times they share."""
    ta = np.round(np.asarray(a["robot_time"]) * 1e6).astype(np.int64)
    tb = np.round(np.asarray(b["robot_time"]) * 1e6).astype(np.int64)
    _, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    return {k: np.asarray(a[k])[ia] for k in a.keys()}, {k: np.asarray(b[k])[ib] for k in b.keys()}


def _by_wall(a: dict[str, Any], b: Any) -> dict[str, Any]:
    """Rows of ``b`` current at the wall time of each row of ``a`` (both drivers' monotonic clock)."""
    j = np.searchsorted(np.asarray(b["wall_time"]), np.asarray(a["wall_time"]), side="right") - 1
    j = np.clip(j, 0, len(b["wall_time"]) - 1)
    return {k: np.asarray(b[k])[j] for k in b.keys()}


def run_two(folder: Path, cycles: int, *, kill_geometry_after: int | None = None,
            restart_geometry_after: int | None = None, r1_scenario: Path | None = None,
            mode: str = "lockstep", resume_cycles: int | None = None) -> TwoRun:
    """Run the cell until robot 1 has ``cycles`` commanding cycles.

    Args:
        folder: Logs, recordings and summaries.
        cycles: Commanding cycles of robot 1.
        kill_geometry_after: SIGKILL the geometry process once robot 1's controller has computed
            this many commanding cycles.
        restart_geometry_after: Start a new geometry process once robot 1's driver has this many
            commanding cycles (after the kill).
        r1_scenario: Another scenario of robot 1 (e.g. with pushes).
        mode: Timing mode of the cell.
        resume_cycles: With a restart: end the run (SIGTERM to robot 1's driver, which saves
            its recording) once robot 1's controller has run this many commanding cycles on
            fresh critical points again (``cycles`` is then only the budget). After an outage
            the robots are out of step and robot 1 holds until it has caught up with robot 2,
            which takes as long as robot 2 ran ahead.
    """
    cell = write_two_cell(folder, r1_scenario=r1_scenario, mode=mode)
    data = yaml.safe_load(cell.read_text(encoding="utf-8"))
    standby = None
    if restart_geometry_after is not None:
        standby = StandbyGeometry("geometry_restarted", cell, folder,
                                  summary=folder / "geometry_restarted.json",
                                  compute_log=folder / "geometry_restarted_us.npy")
    with processes() as start, contextlib.ExitStack() as cleanup:
        if standby is not None:
            cleanup.callback(standby.stop)
        def geometry(tag: str) -> Any:
            args = ["geometry", str(cell), "--summary", str(folder / f"geometry{tag}.json"),
                    "--compute-log", str(folder / f"geometry{tag}_us.npy")]
            return start(f"geometry{tag}", args, folder)

        drivers = [start(f"{r}.driver", ["driver", str(cell), "--robot", r, "--cycles", str(n),
                                         "--record", str(folder / f"{r}.npz")], folder)
                   for r, n in (("r1", cycles), ("r2", cycles + _OBSTACLE_MARGIN))]
        geo = geometry("")
        ctl = [start(f"{r}.controller", ["controller", str(cell), "--robot", r, "--summary",
                                         str(folder / f"{r}.controller.json")], folder) for r in ("r1", "r2")]
        if kill_geometry_after is not None:
            from service.bus.presence import query_status

            with client(data["robots"][0]["controller"]["listen"][0],
                        data["robots"][0]["driver"]["listen"][0]) as s:
                def reached(key: str, n: int) -> bool:
                    st = query_status(s, key, timeout=0.5)
                    return any(v.get("commanding_cycles", 0) >= n for v in st.values())

                assert wait_for(lambda: reached("two/r1/controller/status", kill_geometry_after),
                                timeout=120, period=0.002), ctl[0].log()
                geo.signal(signal.SIGKILL)
                geo.wait(timeout=10)
                if standby is not None and restart_geometry_after is not None:
                    assert wait_for(lambda: reached("two/r1/driver/status", restart_geometry_after),
                                    timeout=120, period=0.001), drivers[0].log()
                    standby.go()
                    geo = standby
                    if resume_cycles is not None:
                        fresh_at = wait_for(lambda: _fresh_cycles(s), timeout=300, period=0.01)
                        assert fresh_at, "no fresh critical points after the restart"
                        assert wait_for(lambda: reached("two/r1/controller/status", fresh_at + resume_cycles),
                                        timeout=300, period=0.005), ctl[0].log()
                        drivers[0].signal(signal.SIGTERM)
        assert drivers[0].wait(timeout=300) == 0, drivers[0].log()
        assert drivers[1].stop() == 0, drivers[1].log()
        for c in ctl:
            c.stop()
        tag = "" if kill_geometry_after is None else "_restarted"
        alive = kill_geometry_after is None or restart_geometry_after is not None
        if alive:
            assert geo.stop() == 0, geo.log()
    geometry_summary = json.loads((folder / f"geometry{tag}.json").read_text()) if alive else {}
    us = np.load(folder / f"geometry{tag}_us.npy") if alive else None
    raw2 = np.load(folder / "r2.npz")
    r1, r2 = _matched(np.load(folder / "r1.npz"), raw2)
    controller1 = json.loads((folder / "r1.controller.json").read_text())
    return TwoRun(r1, r2, _by_wall(r1, raw2), controller1, geometry_summary, us)


@dataclass
class Distances:
    """Robot 1's rows along a run, from the true joint positions and velocities.

    Attributes:
        t: Robot 1's controller time [s], shape (k,).
        names: Row names ``"capsule/r2.capsule"``.
        d: True distance of every row [m], shape (k, m).
        rate: Relative approach speed of every row ``-ḋ = u·(ẋ_r - ẋ_o)`` [m/s] from both
            robots' joint velocities at the nearest points, shape (k, m).
        tcp_speed: Speed of robot 1's TCP [m/s], shape (k,).
    """

    t: Any
    names: tuple[str, ...]
    d: Any
    rate: Any
    tcp_speed: Any

    @property
    def shortest(self) -> Any:
        """Shortest distance over all rows [m], shape (k,)."""
        return self.d.min(axis=1)

    def links(self) -> tuple[str, ...]:
        """Robot 1's links with rows, in row order."""
        return tuple(dict.fromkeys(n.split("/")[0] for n in self.names))

    def per_link(self) -> tuple[Any, Any]:
        """Shortest distance and the approach speed of that row per link, shapes (k, links)."""
        links = self.links()
        col = np.array([links.index(n.split("/")[0]) for n in self.names])
        d = np.full((len(self.t), len(links)), np.inf)
        v = np.zeros((len(self.t), len(links)))
        for j in range(len(links)):
            sub = np.flatnonzero(col == j)
            k = sub[np.argmin(self.d[:, sub], axis=1)]
            d[:, j] = self.d[np.arange(len(self.t)), k]
            v[:, j] = self.rate[np.arange(len(self.t)), k]
        return d, v


def distances(run: TwoRun, *, frozen_r2_at: float | None = None, wall: bool = False) -> Distances:
    """True rows of robot 1 along the run (every pair, no cutoff).

    Args:
        run: The run.
        frozen_r2_at: Hold robot 2 at its state of this time [s] (robot 1's approach towards
            where robot 2 last was); default its recorded motion.
        wall: Pair robot 1's rows with robot 2's by wall time (``TwoRun.r2_wall``).
    """
    cfg = load_yaml_model(SCENE, SceneConfig).model_copy(update={"cutoff": math.inf, "broad_phase": False})
    scene = cfg.build()
    rc = load_robot_config(ROBOT)
    m1 = RobotModel(rc, frames=(*scene.frames("r1"), "tcp"))
    m2 = RobotModel(rc, frames=scene.frames("r2"))
    t = run.r1["t"]
    k = len(t)
    names = scene.pair_names("r1")
    d = np.full((k, len(names)), np.inf)
    rate = np.zeros((k, len(names)))
    speed = np.zeros(k)
    r2 = run.r2_wall if wall else run.r2
    q2, dq2 = r2["truth/q"], r2["truth/dq"]
    i2 = None if frozen_r2_at is None else int(np.searchsorted(t, frozen_r2_at))
    z = np.zeros(7)
    for i in range(k):
        s1 = m1.update(run.r1["truth/q"][i], run.r1["truth/dq"][i], 0.0)
        j = i if i2 is None else i2
        s2 = m2.update(q2[j], z if i2 is not None else dq2[j], 0.0)
        speed[i] = float(np.linalg.norm(s1.frame("tcp").v[:3]))
        scene.update({"r1": s1, "r2": s2})
        for r, cp in enumerate(scene.critical_points("r1")):
            if cp is None:
                continue
            d[i, r] = cp.distance
            f = s1.frame(cp.frame)
            v_r = f.v[:3] + np.cross(f.v[3:], cp.robot_point - f.p)
            gap = cp.obstacle_point - cp.robot_point
            n = float(np.linalg.norm(gap))
            if n > 1e-9:
                u = gap / n * (1.0 if cp.distance >= 0.0 else -1.0)
                rate[i, r] = float(u @ (v_r - cp.obstacle_velocity))
    return Distances(t, names, d, rate, speed)


def per_link_minimum(dist: Distances) -> dict[str, float]:
    """Smallest distance of each of robot 1's links to robot 2 [m]."""
    d, _ = dist.per_link()
    return {link: float(d[:, j].min()) for j, link in enumerate(dist.links())}


def stale_events(controller: dict[str, Any]) -> list[tuple[float, float]]:
    """``(controller time [s], data age [s])`` of every ``geometry_stale`` event of a controller."""
    out = []
    for e in controller["events"]:
        m = re.match(r"([-\d.]+) geometry_stale: .* ([\d.]+) ms old", e)
        if m:
            out.append((float(m.group(1)), float(m.group(2)) * 1e-3))
    return out


if __name__ == "__main__":
    if len(sys.argv) == 7 and sys.argv[1] == "standby-geometry":
        sys.exit(_standby_geometry(*sys.argv[2:]))
    sys.exit(f"usage: {sys.argv[0]} standby-geometry CELL READY GO SUMMARY COMPUTE_LOG")
