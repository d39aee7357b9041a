"""Key expressions of a cell: data topics per robot and the keys every process declares.

Data (``<cell>`` and ``<robot>`` are names from the cell config)::

    <cell>/<robot>/fri/state        monitoring messages, one per send period (driver)
    <cell>/<robot>/fri/command      commands answering them (controller)
    <cell>/<robot>/sim/truth        simulator ground truth, evaluation only (driver)
    <cell>/<robot>/control/diag     compact controller diagnostics (controller)
    <cell>/<robot>/geometry/critical_points   critical points of the robot's pairs (geometry)

Per process (``<scope>`` is ``<cell>/<robot>/<role>`` for robot processes, ``<cell>/<role>``
for cell-wide ones such as the monitor)::

    <scope>/status      queryable answering a JSON status
    <scope>/alive       liveliness token
    <scope>/heartbeat   application heartbeat published by the main loop
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from service.errors import ConfigError

NAME = re.compile(r"^[A-Za-z0-9_-]+$")
"""What a cell, robot or role name may contain (one key chunk, no wildcards)."""


def check_name(what: str, name: str) -> str:
    """Return ``name`` if it is a valid key chunk, else raise `ConfigError`."""
    if not NAME.match(name):
        raise ConfigError(f"{what}: {name!r} must match {NAME.pattern} (one key chunk, no '/', '*', '$')")
    return name


@dataclass(frozen=True, slots=True)
class ProcessKeys:
    """The keys one process declares.

    Attributes:
        scope: ``<cell>/<robot>/<role>`` or ``<cell>/<role>``.
    """

    scope: str

    @property
    def status(self) -> str:
        """Status queryable."""
        return f"{self.scope}/status"

    @property
    def alive(self) -> str:
        """Liveliness token."""
        return f"{self.scope}/alive"

    @property
    def heartbeat(self) -> str:
        """Heartbeat topic."""
        return f"{self.scope}/heartbeat"


@dataclass(frozen=True, slots=True)
class RobotKeys:
    """Data keys of one robot of a cell."""

    cell: str
    robot: str

    def __post_init__(self) -> None:
        check_name("cell name", self.cell)
        check_name("robot name", self.robot)

    @property
    def prefix(self) -> str:
        """``<cell>/<robot>``."""
        return f"{self.cell}/{self.robot}"

    @property
    def state(self) -> str:
        """FRI monitoring messages."""
        return f"{self.prefix}/fri/state"

    @property
    def command(self) -> str:
        """FRI commands."""
        return f"{self.prefix}/fri/command"

    @property
    def truth(self) -> str:
        """Simulator ground truth."""
        return f"{self.prefix}/sim/truth"

    @property
    def diag(self) -> str:
        """Controller diagnostics."""
        return f"{self.prefix}/control/diag"

    @property
    def critical_points(self) -> str:
        """Critical points of the robot's (link, obstacle) pairs."""
        return f"{self.prefix}/geometry/critical_points"

    def process(self, role: str) -> ProcessKeys:
        """Keys of this robot's process ``role`` (``driver``, ``controller``)."""
        return ProcessKeys(f"{self.prefix}/{check_name('role', role)}")


def cell_process(cell: str, role: str) -> ProcessKeys:
    """Keys of a cell-wide process (``monitor``, ``launcher``)."""
    return ProcessKeys(f"{check_name('cell name', cell)}/{check_name('role', role)}")


def all_states(cell: str) -> str:
    """Key expression of every robot's monitoring messages in ``cell``."""
    return f"{check_name('cell name', cell)}/*/fri/state"


def all_status(cell: str) -> str:
    """Selector of every status queryable of ``cell``."""
    return f"{check_name('cell name', cell)}/**/status"


def all_alive(cell: str) -> str:
    """Key expression of every liveliness token of ``cell``."""
    return f"{check_name('cell name', cell)}/**/alive"


def all_of(cell: str, topic: str) -> str:
    """Key expression of one data topic (e.g. ``fri/state``) of every robot of ``cell``."""
    return f"{check_name('cell name', cell)}/*/{topic}"
