from pathlib import Path

import pytest
import yaml
from cell_helpers import POSTURE

from service.config.cell import load_cell, load_robot_setup
from service.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _write(tmp_path, data):
    p = tmp_path / "cell.yaml"
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


def _cell(**over):
    base = {
        "robots": [{"name": "r1", "scenario": str(POSTURE),
                    "driver": {"listen": ["tcp/127.0.0.1:17001"]},
                    "controller": {"listen": ["tcp/127.0.0.1:17002"]}}],
        "monitor": {"process": {"listen": ["tcp/127.0.0.1:17003"]}},
    }
    base.update(over)
    return base


def test_default_cell_loads_and_derives_the_connections():
    cell = load_cell(ROOT / "configs/cells/default.yaml")
    r = cell.robot(None)
    setup = load_robot_setup(cell, "iiwa")
    assert setup.dt == 0.001 and setup.id == 1 and setup.keys.state == "cell/iiwa/fri/state"
    assert cell.driver_bus(r).connect == []
    assert cell.controller_bus(r).connect == r.driver.listen
    assert set(cell.monitor_bus().connect) == set(r.driver.listen + r.controller.listen)
    assert cell.client_bus().listen == []
    for _who, proc in cell.processes():
        assert all(ep.startswith("tcp/127.0.0.1:") for ep in proc.listen)


def test_explicit_connect_overrides_the_derived_one(tmp_path):
    data = _cell()
    data["robots"][0]["controller"]["connect"] = ["tcp/127.0.0.1:17999"]
    cell = load_cell(_write(tmp_path, data))
    assert cell.controller_bus(cell.robots[0]).connect == ["tcp/127.0.0.1:17999"]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["robots"][0]["controller"].update(listen=["tcp/127.0.0.1:17001"]), "already used by"),
        (lambda d: d["robots"].append(dict(d["robots"][0])), "duplicate robot names"),
        (lambda d: d["robots"][0].update(name="a/b"), r"robots\[0\]\.name"),
        (lambda d: d["robots"][0].update(scenario="nope.yaml"), "scenario file not found"),
        (lambda d: d["robots"][0]["driver"].update(listen=["127.0.0.1:1"]), "protocol"),
        (lambda d: d["robots"][0]["driver"].update(cpu=[]), "CPU"),
        (lambda d: d.update(timing={"heartbeat_period": 0.1, "heartbeat_timeout": 0.2}), "heartbeat_timeout"),
        (lambda d: d.update(timing={"mode": "inprocess"}), "timing.mode"),
        (lambda d: d.update(bus={"listen": ["tcp/127.0.0.1:1"]}), "per process"),
        (lambda d: d["robots"][0].update(colour=1), "colour: unknown key"),
    ],
)
def test_bad_cells_are_refused_with_file_key_and_reason(tmp_path, mutate, message):
    data = _cell()
    mutate(data)
    with pytest.raises(ConfigError, match=message) as exc:
        load_cell(_write(tmp_path, data))
    assert "cell.yaml" in str(exc.value)


def test_robot_selection(tmp_path):
    cell = load_cell(_write(tmp_path, _cell()))
    assert cell.robot("r1").name == "r1"
    with pytest.raises(ConfigError, match="no robot 'r2'"):
        cell.robot("r2")
