"""Fuzzing every config loader (robot, scenario, sim, cell, study) with broken YAML files.

A mutated file either loads (the mutation happened to keep it valid) or raises `ConfigError`
naming the file; never another exception. NaN, inf and huge numbers at any numeric key either
fail validation or load into a model that still satisfies its own validation (re-validated
from its dump). Short runs by default; ``-m long`` runs thousands of files per loader.
"""

from __future__ import annotations

import copy
import math
import tempfile
from collections.abc import Callable
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.mujoco_fri.config import load_sim_config
from service.config.base import load_yaml_model
from service.config.cell import load_cell
from service.config.robot import load_robot_config
from service.config.scenario import load_scenario
from service.errors import ConfigError
from service.scenario.study import StudyConfig

ROOT = Path(__file__).resolve().parents[2]
SOURCES: dict[str, tuple[Path, Callable[[Path], Any]]] = {
    "robot": (ROOT / "configs/robots/iiwa14/robot.yaml", load_robot_config),
    "scenario": (ROOT / "tests/cell/data/posture.yaml", load_scenario),
    "sim": (ROOT / "configs/sim/iiwa14_push.yaml", lambda p: load_sim_config(p, dof=7)),
    "cell": (ROOT / "configs/cells/default.yaml", load_cell),
    "study": (ROOT / "configs/studies/ch3_push.yaml", lambda p: _validate_study(p)),
}


def _validate_study(path: Path) -> StudyConfig:
    """What `run_study` validates before anything runs: the study and every run's scenario."""
    cfg = load_yaml_model(path, StudyConfig)
    for run in cfg.runs:
        load_scenario(run.scenario, dict(run.overrides))
    return cfg
NAMES = list(SOURCES)
TMP = Path(tempfile.mkdtemp(prefix="phri_fuzz_"))


def _absolute(value: Any, base: Path) -> Any:
    """The YAML data with every relative path that exists beside ``base`` made absolute."""
    if isinstance(value, dict):
        return {k: _absolute(v, base) for k, v in value.items()}
    if isinstance(value, list):
        return [_absolute(v, base) for v in value]
    if isinstance(value, str) and ("/" in value or value.endswith((".yaml", ".urdf"))):
        p = base / value
        if p.exists():
            return str(p.resolve())
    return value


BASE = {k: _absolute(yaml.safe_load(p.read_text()), p.parent) for k, (p, _f) in SOURCES.items()}


def _paths(value: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path (dict keys and list indices) in ``value``."""
    out = [prefix] if prefix else []
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += _paths(v, (*prefix, i))
    return out


PATHS = {k: _paths(v) for k, v in BASE.items()}
NASTY = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 10**30, -(10**30), 0, -1, 0.0, -0.0, "",
                     None, True, [], {}, "nan", ".inf", [math.nan], {"deg": math.nan}, {"deg": "x"}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.text(max_size=20),
    st.lists(st.floats(allow_nan=True), max_size=9),
)


def _set(data: Any, path: tuple[Any, ...], value: Any, *, delete: bool = False) -> None:
    node = data
    for k in path[:-1]:
        node = node[k]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value


@st.composite
def broken_file(draw: st.DrawFn, name: str) -> str:
    """YAML text: the valid file with a few values replaced, deleted or keys added, or noise."""
    kind = draw(st.sampled_from(["values", "values", "values", "truncate", "noise"]))
    data = yaml.safe_load(yaml.safe_dump(BASE[name]))
    if kind == "noise":
        return draw(st.text(max_size=300))
    text = yaml.safe_dump(data)
    if kind == "truncate":
        return text[:draw(st.integers(0, len(text)))]
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(data)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "unknown"]))
        try:
            if action == "replace":
                # A copy: sampled_from hands out the same [] / {} object, which placed twice
                # (once inside the other) would make the data self-referencing.
                _set(data, path, copy.deepcopy(draw(NASTY)))
            elif action == "delete":
                _set(data, path, None, delete=True)
            else:
                parent = data
                for k in path[:-1]:
                    parent = parent[k]
                if isinstance(parent, dict):
                    parent[draw(st.sampled_from(["bogus", "extra_key"]))] = 1
        except (KeyError, IndexError, TypeError):
            continue
    return yaml.safe_dump(data, allow_unicode=True)


def _load(name: str, text: str) -> bool:
    path = TMP / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    _src, loader = SOURCES[name]
    try:
        loaded = loader(path)
    except ConfigError as err:
        msg = str(err)
        assert str(path) in msg or "scenario" in msg, msg
        assert len(msg) > len(str(path)) + 3, msg
        return False
    model = loaded[0] if isinstance(loaded, tuple) else loaded
    # a model that loaded must survive its own validation again (no NaN slipped past a check)
    type(model).model_validate(model.model_dump(), context={"base_dir": TMP})
    return True


def test_the_valid_files_load():
    for name in NAMES:
        _load(name, yaml.safe_dump(BASE[name]))


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=timedelta(seconds=5), derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.data())
def test_broken_config_files_raise_config_error(name, data):
    _load(name, data.draw(broken_file(name)))


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_numbers_at_every_numeric_key_are_handled(name):
    """NaN at each numeric leaf: ConfigError; inf/huge: ConfigError or a self-consistent model
    (inf is a valid "no limit" in some fields)."""
    for path in PATHS[name]:
        node = BASE[name]
        for k in path:
            node = node[k]
        if not isinstance(node, int | float) or isinstance(node, bool):
            continue
        for bad in (math.nan, math.inf, -math.inf, 1e308):
            data = yaml.safe_load(yaml.safe_dump(BASE[name]))
            _set(data, path, bad)
            loaded = _load(name, yaml.safe_dump(data))
            assert not (loaded and math.isnan(bad)), f"{name}: NaN accepted at {path}"


@pytest.mark.long
@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=3000, deadline=timedelta(seconds=5), database=None,
          suppress_health_check=list(HealthCheck))
@given(st.data())
def test_long_broken_config_files(name, data):
    _load(name, data.draw(broken_file(name)))
