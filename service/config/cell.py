"""Cell configuration: the robots of a cell, their processes' endpoints, timing and monitoring.

One YAML file describes a whole cell; `phri up` starts every process from it, and each process
reads the same file and picks its own part. Each robot runs one driver and one controller from
its scenario file (robot description, simulation, controller stack, initial state, seed).

Endpoints: every process lists what it ``listen``s on. Who connects to whom follows from the
roles (the controller connects to its driver, the monitor and ``phri status`` connect to
everything), unless a process gives ``connect`` explicitly. Spreading a cell over several
hosts needs only other endpoints, e.g. the driver listening on ``tcp/192.168.10.2:7447``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from service.bus.keys import NAME, RobotKeys
from service.bus.session import BusConfig, check_endpoints, check_transport
from service.config.base import StrictModel, load_yaml_model, resolve_file
from service.errors import ConfigError

if TYPE_CHECKING:
    from service.config.robot import RobotConfig
    from service.config.scenario import ScenarioConfig

Mode = Literal["realtime", "lockstep"]


class ProcessConfig(StrictModel):
    """Where one process sits on the bus and on the machine.

    Attributes:
        listen: Endpoints it listens on (``tcp/127.0.0.1:7447``); empty: none.
        connect: Endpoints it connects to; None: derived from the roles.
        cpu: CPUs to pin the process to (``os.sched_setaffinity``); None: not pinned.
        rt_priority: Run the process (and the threads it starts) under the SCHED_FIFO real-time
            policy at this priority (1-99; needs the privilege, else a warning and normal
            scheduling); None: normal scheduling. Drivers and controllers apply it in realtime
            mode only (lockstep keeps a CPU busy, which the kernel's real-time throttling would
            stall). Do not combine with ``timing.spin`` on a CPU other processes need.
        bus_cpu: CPUs for the threads the bus session starts (Zenoh's runtime: receiving,
            sending, keep-alives); the main thread stays on ``cpu``. None: with the main thread.
            Drivers and controllers, realtime mode (lockstep with ``timing.spin`` leaves those
            threads unpinned anyway).
    """

    listen: list[str] = Field(default_factory=list)
    connect: list[str] | None = None
    cpu: list[int] | None = None
    rt_priority: int | None = Field(default=None, ge=1, le=99)
    bus_cpu: list[int] | None = None

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, value: list[str] | None) -> list[str] | None:
        return None if value is None else check_endpoints(value)

    @field_validator("cpu", "bus_cpu")
    @classmethod
    def _cpus(cls, value: list[int] | None) -> list[int] | None:
        if value is not None and (not value or any(c < 0 for c in value)):
            raise ValueError(f"expected a non-empty list of CPU numbers >= 0, got {value}")
        return value


class TimingConfig(StrictModel):
    """Timing of the FRI exchange on the bus.

    Attributes:
        mode: ``realtime`` (the driver paces the send period against the wall clock) or
            ``lockstep`` (the driver steps when the command for the current counter arrived).
        reply_window: Realtime: fraction of the period after the state's publication the driver
            waits for the command before it counts the cycle as missed.
        lockstep_timeout: Lockstep: longest wait for one command [s] before the cycle counts as
            missed (a stalled or gone controller is detected earlier by its heartbeat).
        stale_timeout: Controller: a gap in the state stream longer than this [s] makes it stop
            commanding and report it; it resumes with a fresh velocity estimate.
        heartbeat_period: Heartbeat period of every process [s].
        heartbeat_timeout: Heartbeat age beyond which a peer counts as stalled [s].
        late_reply: Controller: a reply taking longer than this fraction of the period from the
            state's arrival counts as a late cycle.
        spin: Driver and controller poll for the next message for up to this long [s]
            (yielding the CPU between polls) before they block. Spinning avoids the wake-up
            latency of a sleeping thread (large on virtual machines) but keeps a CPU busy: use
            it with the processes pinned to CPUs of their own. 0: always block.
        spin_lead: Realtime controller: block until this long [s] before the next state is
            due (predicted from the arrival phase of the last states), then poll until it
            arrives (at most ``spin_lead`` + half a period, then block again). The CPU stays
            awake where the state arrives, without the busy loop of ``spin`` (which a
            SCHED_FIFO process must not run all the time: the kernel's real-time throttling
            stalls it). Replaces ``spin`` on the controller's side; 0: off.
    """

    mode: Mode = "realtime"
    reply_window: float = Field(default=0.8, gt=0, le=1)
    lockstep_timeout: float = Field(default=2.0, gt=0)
    stale_timeout: float = Field(default=0.02, gt=0)
    heartbeat_period: float = Field(default=0.02, gt=0)
    heartbeat_timeout: float = Field(default=0.25, gt=0)
    late_reply: float = Field(default=0.5, gt=0, le=1)
    spin: float = Field(default=0.0, ge=0, le=0.01)
    spin_lead: float = Field(default=0.0, ge=0, le=0.001)

    @model_validator(mode="after")
    def _heartbeat(self) -> TimingConfig:
        if self.heartbeat_timeout < 3 * self.heartbeat_period:
            raise ValueError(
                f"heartbeat_timeout ({self.heartbeat_timeout} s) must be >= 3 heartbeat periods "
                f"({3 * self.heartbeat_period} s)"
            )
        return self


class RobotEntry(StrictModel):
    """One robot of the cell.

    Attributes:
        name: Robot name (key chunk: letters, digits, ``_``, ``-``).
        id: Robot id in every message header (default: position in the list, from 1).
        scenario: Scenario YAML (robot, sim, controller, initial state, seed), relative to the
            cell file.
        driver: The driver process.
        controller: The controller process (unused with ``motion: own``).
        motion: ``bus``: its controller process commands it over the bus. ``own``: a second
            robot as obstacle on its own motion: the driver runs the scenario's controller in
            its own loop, no controller process is started for it, and commands on the bus are
            counted and ignored; in lockstep it steps with the cell's bus-commanded robots
            (`drivers.mujoco_fri_node`).
        diag_every: The controller publishes diagnostics every N-th cycle.
        truth_every: The driver publishes ground truth every N-th cycle (0: never).
        auto_command: The driver starts the TORQUE overlay when the session is
            MONITORING_READY (and acknowledges a finished safety stop first).
    """

    name: str = Field(pattern=NAME.pattern)
    id: int | None = Field(default=None, ge=1, le=0xFFFFFFFF)
    scenario: Path
    driver: ProcessConfig
    controller: ProcessConfig = Field(default_factory=ProcessConfig)
    motion: Literal["bus", "own"] = "bus"
    diag_every: int = Field(default=10, ge=1)
    truth_every: int = Field(default=10, ge=0)
    auto_command: bool = True

    @field_validator("scenario", mode="before")
    @classmethod
    def _resolve(cls, value: Any, info: ValidationInfo) -> Any:
        return resolve_file(value, info, "scenario file")


class MonitorConfig(StrictModel):
    """The Rerun monitor process.

    Attributes:
        enabled: ``phri up`` starts it.
        process: Its bus endpoints and CPUs.
        output: ``auto`` (spawn a viewer when a display exists, else write ``rrd``),
            ``rrd``, ``spawn`` or ``connect``.
        rrd: Recording file for ``rrd`` output (relative to the working directory).
        url: Viewer address for ``connect`` (e.g. ``rerun+http://127.0.0.1:9876/proxy``).
        rate_hz: Rows per second logged per time series (decimation of the incoming streams).
        batch_s: Seconds of data per ``send_columns`` batch.
        flush_s: Flush period of the recording [s] (what survives a hard kill).
    """

    enabled: bool = True
    process: ProcessConfig = Field(default_factory=ProcessConfig)
    output: Literal["auto", "rrd", "spawn", "connect"] = "auto"
    rrd: Path = Path("out/cell.rrd")
    url: str = "rerun+http://127.0.0.1:9876/proxy"
    rate_hz: float = Field(default=100.0, gt=0, le=1000)
    batch_s: float = Field(default=0.5, gt=0)
    flush_s: float = Field(default=1.0, gt=0)


class GeometryConfig(StrictModel):
    """The geometry (FCL distance) process of the cell (`geometry.node`).

    Attributes:
        scene: Collision-scene YAML (`geometry.distance.SceneConfig`; robot names are the cell's),
            relative to the cell file. The controllers' bus-fed obstacle constraints name the
            same file.
        rate_hz: Realtime: geometry cycles per second (on the newest states). Lockstep: one cycle
            per common state counter of all robots, and the controllers of the scene's robots
            wait for it (a barrier that keeps the robots in step).
        process: Its bus endpoints and CPUs.
        velocity_filter_hz: Cut-off of the joint-velocity estimate of each robot [Hz].
        spin: Poll for the next state this long [s] before blocking (0: block at once). A
            process that blocks lets its CPU idle, and the next cycle then starts on cold
            caches: on the 2-vCPU VM the cycle's p99 rose from 151-181 µs (cycles back to back)
            to 206-314 µs with 0.8 ms sleeps between cycles, and was 165-172 µs with 0.8 ms of
            polling (docs/performance.md). Only for a geometry process with a CPU of its own:
            under SCHED_FIFO its polling keeps processes of lower priority on that CPU from
            running.
    """

    scene: Path
    rate_hz: float = Field(default=1000.0, gt=0, le=10000)
    process: ProcessConfig = Field(default_factory=ProcessConfig)
    velocity_filter_hz: float = Field(default=250.0, gt=0)
    spin: float = Field(default=0.0, ge=0, le=0.005, allow_inf_nan=False)

    @field_validator("scene", mode="before")
    @classmethod
    def _resolve(cls, value: Any, info: ValidationInfo) -> Any:
        return resolve_file(value, info, "scene file")


class SecurityConfig(StrictModel):
    """Bus security of the cell (`service.bus.security`): authentication and access control.

    Attributes:
        mode: ``on``: every process authenticates with its identity and enforces the cell's
            access-control rules (a missing credentials or certificate file is an error);
            ``off``: no security (development only; a ``tls`` cell cannot run so); ``auto``: on
            when the credentials file exists (with ``usrpwd: false``: the CA certificate).
            ``phri up`` runs ``on`` (creating the credentials file when absent) unless given
            ``--insecure``; the processes take ``--secure`` / ``--insecure`` to override this setting.
        credentials: The credentials file (``user:password`` lines, relative to the cell file);
            create it with ``phri credentials <cell.yaml>``.
        transport: ``tcp``: plain TCP endpoints, identities by user/password. ``tls``: mutual
            TLS; every endpoint is ``tls/<host>:<port>``, every process presents its identity's
            certificate and accepts only peers with a certificate of the cell's CA, and access
            control also checks the certificate's common name.
        certs: The certificates folder (CA and one key/certificate per identity, relative to the
            cell file); None: ``certs/`` beside the credentials file (see `cert_dir`). Create
            it with ``phri certs <cell.yaml>``.
        usrpwd: Under ``tls``, user/password authentication stays on top of the certificates
            (defence in depth: a process needs its key and its password); ``false``: certificates
            only. Must stay on under ``tcp``.
        verify_name: Under ``tls``, the connecting side checks that the listener's certificate
            names the endpoint's host (the certificates name their process's listen hosts).
    """

    mode: Literal["auto", "on", "off"] = "auto"
    credentials: Path = Field(default=Path("runs/credentials"), validate_default=True)
    transport: Literal["tcp", "tls"] = "tcp"
    certs: Path | None = None
    usrpwd: bool = True
    verify_name: bool = True

    @field_validator("credentials", "certs", mode="before")
    @classmethod
    def _relative(cls, value: Any, info: ValidationInfo) -> Any:
        if isinstance(value, str | Path):
            path = Path(value)
            base = (info.context or {}).get("base_dir")
            return Path(base) / path if not path.is_absolute() and base is not None else path
        return value

    @model_validator(mode="after")
    def _usrpwd(self) -> SecurityConfig:
        if not self.usrpwd and self.transport != "tls":
            raise ValueError("usrpwd: false needs transport 'tls' (else the processes have no identity)")
        return self

    @property
    def tls(self) -> bool:
        """The transport is mutual TLS."""
        return self.transport == "tls"

    @property
    def key_file(self) -> Path:
        """The file whose presence turns ``auto`` on (credentials; the CA certificate without usrpwd)."""
        from service.bus.security import CA_CERT

        return self.credentials if self.usrpwd else self.cert_dir / CA_CERT

    @property
    def cert_dir(self) -> Path:
        """The certificates folder (``certs``, else ``certs/`` beside the credentials file)."""
        return self.certs if self.certs is not None else self.credentials.parent / "certs"


class CellConfig(StrictModel):
    """A cell.

    Attributes:
        name: Cell name, the first chunk of every key.
        timing: Timing mode and deadlines.
        bus: Zenoh settings shared by every process (endpoints come from the processes).
        robots: The robots.
        monitor: The monitor.
        geometry: The geometry process (None: the cell has none).
        duration: Run this long [s] after the first commanding cycle, then stop (None: until
            stopped).
        log_dir: Folder for the children's log files under ``phri up`` (None: inherit stderr).
        security: Bus authentication and access control.
    """

    name: str = Field(default="cell", pattern=NAME.pattern)
    timing: TimingConfig = Field(default_factory=TimingConfig)
    bus: BusConfig = Field(default_factory=BusConfig)
    robots: list[RobotEntry] = Field(min_length=1)
    monitor: MonitorConfig = Field(default_factory=MonitorConfig)
    geometry: GeometryConfig | None = None
    duration: float | None = Field(default=None, gt=0)
    log_dir: Path | None = None
    security: SecurityConfig = Field(default_factory=SecurityConfig)

    @model_validator(mode="before")
    @classmethod
    def _security_section(cls, data: Any) -> Any:
        # validate an absent section too, so its default credentials path resolves against the file
        if isinstance(data, dict) and "security" not in data:
            return {**data, "security": {}}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> CellConfig:
        names = [r.name for r in self.robots]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"robots: duplicate robot names {dup}")
        ids = [self.robot_id(r) for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robots: duplicate robot ids {ids}")
        if self.bus.listen or self.bus.connect:
            raise ValueError("bus: give endpoints per process (driver/controller/monitor .listen), not here")
        seen: dict[str, str] = {}
        for who, proc in self.processes():
            for ep in proc.listen:
                if ep in seen:
                    raise ValueError(f"{who}.listen: endpoint {ep} already used by {seen[ep]}")
                seen[ep] = who
        for r in self.robots:
            if r.motion == "bus" and not r.driver.listen and r.controller.connect is None:
                raise ValueError(f"robots.{r.name}.driver.listen: needed (the controller connects to it)")
        for who, proc in self.processes():
            check_transport(proc.listen, tls=self.security.tls, where=f"{who}.listen")
            check_transport(proc.connect or [], tls=self.security.tls, where=f"{who}.connect")
        return self

    def processes(self) -> list[tuple[str, ProcessConfig]]:
        """``(dotted name, process)`` of every process (no controller for a robot on its own motion)."""
        out: list[tuple[str, ProcessConfig]] = []
        for r in self.robots:
            out.append((f"robots.{r.name}.driver", r.driver))
            if r.motion == "bus":
                out.append((f"robots.{r.name}.controller", r.controller))
        if self.geometry is not None:
            out.append(("geometry.process", self.geometry.process))
        out.append(("monitor.process", self.monitor.process))
        return out

    def robot(self, name: str | None) -> RobotEntry:
        """The robot called ``name`` (None: the only one).

        Raises:
            ConfigError: No such robot, or None with several robots.
        """
        if name is None:
            if len(self.robots) != 1:
                raise ConfigError(f"cell {self.name!r} has {len(self.robots)} robots: name one of "
                                  f"{[r.name for r in self.robots]}")
            return self.robots[0]
        for r in self.robots:
            if r.name == name:
                return r
        raise ConfigError(f"cell {self.name!r}: no robot {name!r} (robots: {[r.name for r in self.robots]})")

    def robot_id(self, robot: RobotEntry) -> int:
        """The robot's id (configured, or its position from 1)."""
        return robot.id if robot.id is not None else self.robots.index(robot) + 1

    def keys(self, robot: RobotEntry) -> RobotKeys:
        """Key expressions of ``robot``."""
        return RobotKeys(self.name, robot.name)

    def _bus(self, proc: ProcessConfig, derived: list[str], identity: str | None = None) -> BusConfig:
        connect = proc.connect if proc.connect is not None else derived
        bus = self.bus.model_copy(update={"listen": list(proc.listen), "connect": list(connect)})
        return bus if identity is None else self.secure_bus(bus, identity)

    @property
    def secure(self) -> bool:
        """The processes authenticate and enforce access control (see `SecurityConfig.mode`)."""
        sec = self.security
        return sec.mode == "on" or (sec.mode == "auto" and sec.key_file.is_file())

    def with_security(self, mode: Literal["auto", "on", "off"]) -> CellConfig:
        """A copy of the cell with ``security.mode`` set (e.g. from ``--secure`` / ``--insecure``)."""
        return self.model_copy(update={"security": self.security.model_copy(update={"mode": mode})})

    def secure_bus(self, bus: BusConfig, identity: str) -> BusConfig:
        """``bus`` with the authentication of ``identity`` and the cell's access-control rules.

        Unchanged when the cell is not `secure`. Under ``transport: tls``: the identity's mutual
        TLS (certificate and key from `SecurityConfig.cert_dir`), and user/password on top when
        ``security.usrpwd``.

        Raises:
            ConfigError: The credentials file is missing or has no entry for ``identity``; a
                certificate or key is missing (naming the file); a ``tls`` cell that is not secure.
        """
        sec = self.security
        if not self.secure:
            if sec.tls:
                raise ConfigError(
                    f"cell {self.name!r}: security.transport is 'tls' but security is off (mode "
                    f"{sec.mode!r}{', ' + str(sec.key_file) + ' missing' if sec.mode == 'auto' else ''}): "
                    "create the files (phri credentials / phri certs <cell.yaml>) and run secure"
                )
            return bus
        from service.bus.security import acl_rules, auth_for, tls_for

        users = self.identities()
        auth = None
        if sec.usrpwd:
            auth, known = auth_for(sec.credentials, identity)
            users = sorted(set(users) | set(known))
        tls = tls_for(sec.cert_dir, identity, verify_name=sec.verify_name) if sec.tls else None
        rules = acl_rules(self.name, [r.name for r in self.robots])
        return bus.model_copy(update={"auth": auth, "tls": tls, "acl": rules, "known_users": users})

    def listen_hosts(self) -> dict[str, list[str]]:
        """Identity -> the hosts its process listens on (what its certificate names)."""
        from service.bus.security import endpoint_host

        out: dict[str, list[str]] = {i: [] for i in self.identities()}
        who = {f"robots.{r.name}.{role}": f"{r.name}.{role}" for r in self.robots
               for role in ("driver", "controller")}
        who |= {"geometry.process": "geometry", "monitor.process": "monitor"}
        for name, proc in self.processes():
            hosts = out[who[name]]
            hosts += [h for h in map(endpoint_host, proc.listen) if h not in hosts]
        return out

    def identities(self) -> list[str]:
        """Every bus identity of the cell (the users of its credentials file)."""
        from service.bus.security import identities

        return identities([r.name for r in self.robots])

    def driver_bus(self, robot: RobotEntry) -> BusConfig:
        """Bus settings of ``robot``'s driver.

        It connects to nothing by default; a robot on its own motion connects to the drivers of
        the bus-commanded robots, whose states pace it in lockstep.
        """
        derived = [] if robot.motion == "bus" else [
            ep for r in self.robots if r.motion == "bus" and r is not robot for ep in r.driver.listen]
        return self._bus(robot.driver, derived, f"{robot.name}.driver")

    def controller_bus(self, robot: RobotEntry) -> BusConfig:
        """Bus settings of ``robot``'s controller (connects to its driver, and the geometry process)."""
        derived = list(robot.driver.listen)
        if self.geometry is not None:
            derived += self.geometry.process.listen
        return self._bus(robot.controller, derived, f"{robot.name}.controller")

    def geometry_bus(self) -> BusConfig:
        """Bus settings of the geometry process (connects to every driver by default)."""
        if self.geometry is None:
            raise ConfigError(f"cell {self.name!r} has no geometry section")
        drivers = [ep for r in self.robots for ep in r.driver.listen]
        return self._bus(self.geometry.process, drivers, "geometry")

    def every_listen(self, *, skip_monitor: bool = False) -> list[str]:
        """Every listen endpoint of the cell's processes."""
        eps: list[str] = []
        for who, proc in self.processes():
            if skip_monitor and who == "monitor.process":
                continue
            eps += proc.listen
        return eps

    def monitor_bus(self) -> BusConfig:
        """Bus settings of the monitor (connects to every robot process by default)."""
        return self._bus(self.monitor.process, self.every_listen(skip_monitor=True), "monitor")

    def client_bus(self, identity: str = "status") -> BusConfig:
        """Bus settings of a short-lived client such as ``phri status`` (listens on nothing)."""
        return self.secure_bus(self.bus.model_copy(update={"listen": [], "connect": self.every_listen()}),
                               identity)


def load_cell(path: Path | str) -> CellConfig:
    """Load a cell YAML (scenario files are only checked to exist; see `load_robot_setup`).

    Raises:
        ConfigError: Naming the file, the key and the reason.
    """
    return load_yaml_model(path, CellConfig)


@dataclass(frozen=True, slots=True)
class RobotSetup:
    """One robot of a cell with its scenario loaded.

    Attributes:
        entry: The cell's entry for the robot.
        id: Robot id of the message headers.
        keys: Its key expressions.
        scenario: The scenario (sim, controller, initial state, seed).
        robot: The robot description.
    """

    entry: RobotEntry
    id: int
    keys: RobotKeys
    scenario: ScenarioConfig
    robot: RobotConfig

    @property
    def dt(self) -> float:
        """Send (control) period [s]."""
        return float(self.scenario.sim.control_period)


def load_robot_setup(cell: CellConfig, name: str | None) -> RobotSetup:
    """Load the scenario and robot description of robot ``name`` (None: the only robot).

    Raises:
        ConfigError: As `load_scenario`, or an unknown robot.
    """
    from service.config.scenario import load_scenario  # heavy: the solver/task/constraint registry

    entry = cell.robot(name)
    scenario, robot = load_scenario(entry.scenario)
    return RobotSetup(entry, cell.robot_id(entry), cell.keys(entry), scenario, robot)
