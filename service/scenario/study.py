"""Studies: several scenario runs side by side (methods, seeds), with comparison figures.

A study YAML lists runs; each names a scenario file, optional dotted-key overrides and an
optional list of seeds (one run per seed, e.g. random initial configurations). Figures are
functions named by import path, ``package.module:function``, called as
``function(study: StudyResult, out_dir: Path) -> list[Path]``.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationInfo, field_validator

from service.config.base import StrictModel, load_yaml_model, resolve_file
from service.config.scenario import load_scenario
from service.errors import ConfigError
from service.scenario.recording import Recording
from service.scenario.runner import RunResult, run_scenario


class StudyRun(StrictModel):
    """One entry of a study.

    Attributes:
        label: Unique label (output sub-folder, legend entry).
        scenario: Scenario YAML (relative to the study file).
        overrides: Dotted keys to set in the scenario before validation.
        seeds: One run per seed (sets the scenario's ``seed``); default: the scenario's own.
    """

    label: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    scenario: Path
    overrides: dict[str, Any] = Field(default_factory=dict)
    seeds: list[int] | None = None

    @field_validator("scenario", mode="before")
    @classmethod
    def _resolve(cls, value: Any, info: ValidationInfo) -> Any:
        return resolve_file(value, info, "scenario file")


class StudyConfig(StrictModel):
    """A study: runs and comparison figures."""

    name: str = Field(min_length=1)
    description: str = ""
    runs: list[StudyRun] = Field(min_length=1)
    figures: list[str] = Field(default_factory=list)

    @field_validator("runs")
    @classmethod
    def _unique(cls, runs: list[StudyRun]) -> list[StudyRun]:
        labels = [r.label for r in runs]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"duplicate run labels {dup}")
        return runs

    @field_validator("figures")
    @classmethod
    def _figure_paths(cls, figs: list[str]) -> list[str]:
        for f in figs:
            if f.count(":") != 1:
                raise ValueError(f"figure {f!r}: expected 'package.module:function'")
        return figs


@dataclass
class StudyEntry:
    """One finished run of a study."""

    label: str
    seed: int
    result: RunResult
    _recording: Recording | None = None

    @property
    def report(self) -> dict[str, Any]:
        """The run's report."""
        return self.result.report

    def recording(self) -> Recording:
        """The run's time series (loaded on first use)."""
        if self._recording is None:
            self._recording = Recording.load(self.result.series_path)
        return self._recording


@dataclass
class StudyResult:
    """All runs of a study, grouped by label in study order."""

    config: StudyConfig
    entries: list[StudyEntry] = field(default_factory=list)

    def by_label(self, label: str) -> list[StudyEntry]:
        """Entries of one run label (one per seed)."""
        return [e for e in self.entries if e.label == label]


def _figure(path: str) -> Callable[[StudyResult, Path], list[Path]]:
    module, _, func = path.partition(":")
    try:
        fn = getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"figures: {path}: cannot import ({exc})") from exc
    return fn  # type: ignore[no-any-return]


def run_study(path: Path | str, out_dir: Path | str, *, progress: bool = False) -> StudyResult:
    """Validate every run of a study first, then run them and draw the figures.

    Writes ``out_dir/<label>[_seed<k>]/`` per run and ``out_dir/study.json``.

    Raises:
        ConfigError: Before anything runs, if any scenario or override is invalid.
    """
    path, out = Path(path), Path(out_dir)
    cfg = load_yaml_model(path, StudyConfig)
    figures = [_figure(f) for f in cfg.figures]
    planned = []
    for run in cfg.runs:
        seeds = run.seeds if run.seeds is not None else [None]
        for seed in seeds:
            overrides = dict(run.overrides)
            if seed is not None:
                overrides["seed"] = seed
            scenario, robot = load_scenario(run.scenario, overrides)
            sub = run.label if seed is None else f"{run.label}_seed{seed}"
            planned.append((run.label, scenario, robot, out / sub))
    result = StudyResult(cfg)
    for label, scenario, robot, sub_dir in planned:
        run_result = run_scenario(scenario, robot, sub_dir, progress=progress)
        result.entries.append(StudyEntry(label, scenario.seed, run_result))
    summary = {
        "study": cfg.name,
        "runs": [
            {"label": e.label, "seed": e.seed, "dir": str(e.result.report_path.parent),
             **{k: e.report[k] for k in ("ok", "scenario", "solver", "limits", "torque", "tracking",
                                          "energy", "timing")}}
            for e in result.entries
        ],
    }
    figs: list[str] = []
    for fn in figures:
        figs += [str(p) for p in fn(result, out)]
    summary["figures"] = figs
    out.mkdir(parents=True, exist_ok=True)
    (out / "study.json").write_text(json.dumps(summary, indent=2))
    return result
