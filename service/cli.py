"""The ``phri`` command line: one entry point, one subcommand per process or tool."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from service.errors import PhriError

DEFAULT_CELL = Path(__file__).resolve().parent.parent / "configs" / "cells" / "default.yaml"
"""The cell ``phri demo`` runs."""


def _cmd_scenario_run(args: argparse.Namespace) -> int:
    if args.mode in ("lockstep", "realtime"):
        from service.nodes.bus_run import run_scenario_on_bus

        report = run_scenario_on_bus(args.scenario, args.mode, args.out, figures=not args.no_figures)
        print(f"report:  {args.out / 'report.json'}")
        return 0 if report["ok"] else 1
    from service.scenario.runner import run_scenario_file

    result = run_scenario_file(args.scenario, args.out, progress=not args.quiet, figures=not args.no_figures)
    print(f"report:  {result.report_path}")
    print(f"series:  {result.series_path}")
    for f in result.figures:
        print(f"figure:  {f}")
    return 0 if result.report["ok"] else 1


def _cmd_scenario_check(args: argparse.Namespace) -> int:
    from service.config.scenario import load_scenario

    cfg, robot = load_scenario(args.scenario)
    print(f"{args.scenario}: ok ({cfg.name}, robot {robot.name}, {len(cfg.controller.tasks)} tasks, "
          f"{len(cfg.controller.constraints)} constraints, solver {cfg.controller.solver.kind})")
    return 0


def _cmd_study_run(args: argparse.Namespace) -> int:
    from service.scenario.study import run_study

    result = run_study(args.study, args.out, progress=args.progress)
    ok = True
    for e in result.entries:
        r = e.report
        ok = ok and bool(r["ok"])
        print(f"{e.label:>24} seed {e.seed:<4} ok={r['ok']}  {e.result.report_path}")
    print(f"summary: {Path(args.out) / 'study.json'}")
    return 0 if ok else 1


def _cmd_demo(args: argparse.Namespace) -> int:
    from service.monitor.demo import run_demo

    result = run_demo(Path(args.out), cell_path=args.cell, scenario=args.scenario, mode=args.mode,
                      duration=args.duration, figures=not args.no_figures)
    r = result.report
    print(f"demo '{r['scenario']}' as a cell ({r['mode']}; driver, controller and monitor over Zenoh): "
          f"ok={r['ok']}, {r['steps']} cycles at {1 / r['dt']:.0f} Hz in {r['wall_time_s']:.1f} s, "
          f"reply p50 {r['controller']['reply_us']['p50']:.0f} µs")
    if r["error"]:
        print(f"problems: {r['error']}")
    print(f"recording (open with `rerun {result.rrd}`): {result.rrd}")
    print(f"report:  {result.report_path}")
    for f in result.figures:
        print(f"figure:  {f}")
    return 0 if r["ok"] else 1


def _cmd_certs(args: argparse.Namespace) -> int:
    from service.bus.security import CA_CERT, write_certs
    from service.config.cell import load_cell

    cell = load_cell(args.cell)
    folder = cell.security.cert_dir
    written = write_certs(folder, cell.listen_hosts(), cell=cell.name, force=args.force)
    if written:
        print(f"wrote {folder}: {CA_CERT} and key/certificate of {', '.join(written)} (keys mode 0600)")
    else:
        print(f"{folder} has every certificate of the cell (use --force to replace the CA and all of them)")
    if cell.security.transport != "tls":
        print(f"note: cell {cell.name!r} has security.transport {cell.security.transport!r}: "
              "the certificates are used with 'tls'")
    return 0


def _cmd_host(args: argparse.Namespace) -> int:
    import json

    from service.nodes import host_tuning as ht

    if args.restore is not None:
        ht.restore(ht.load_saved(args.restore))
        print(f"host settings restored from {args.restore}")
    elif args.tune:
        cpus = tuple(int(c) for c in args.poll_idle_cpus.split(",")) if args.poll_idle_cpus else ()
        rt = None if args.rt_throttle is None else args.rt_throttle == "on"
        old = ht.apply(ht.Tuning(halt_poll_us=args.halt_poll_us, rt_throttle=rt, poll_idle_cpus=cpus))
        ht.save(old, args.save)
        print(f"applied {len(old)} settings; the old values are in {args.save} "
              f"(phri host --restore {args.save})")
    settings = ht.HostSettings.read()
    if args.json:
        print(json.dumps(settings.as_dict(), indent=1))
        return 0
    print(f"CPUs {settings.cpus}, idle driver {settings.idle_driver}, haltpoll poll "
          f"{settings.halt_poll_ns} ns, sched_rt_runtime_us {settings.rt_runtime_us}, "
          f"SCHED_FIFO {'allowed' if settings.can_fifo else 'not allowed'}, boot {settings.boot or '-'}")
    for cpu, rows in settings.idle_states.items():
        print(f"  CPU {cpu} idle states: " + ", ".join(
            f"{s.name} ({s.latency_us} µs{', disabled' if s.disabled else ''})" for s in rows))
    for line in settings.advice():
        print(f"  - {line}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``phri``."""
    p = argparse.ArgumentParser(prog="phri", description="pHRI cell controller")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True)

    sc = sub.add_parser("scenario", help="scenario tools").add_subparsers(dest="scenario_cmd", required=True)
    run = sc.add_parser("run", help="run a scenario in-process and write report, series and figures")
    run.add_argument("scenario", type=Path)
    run.add_argument("--out", type=Path, required=True, help="output folder")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--no-figures", action="store_true", help="skip PNG figures")
    run.add_argument("--mode", choices=("inprocess", "lockstep", "realtime"), default="inprocess",
                     help="inprocess (one loop), or driver and controller processes on the bus")
    run.set_defaults(func=_cmd_scenario_run)
    chk = sc.add_parser("check", help="validate a scenario config without running it")
    chk.add_argument("scenario", type=Path)
    chk.set_defaults(func=_cmd_scenario_check)

    st = sub.add_parser("study", help="several scenario runs side by side").add_subparsers(
        dest="study_cmd", required=True
    )
    srun = st.add_parser("run", help="run every scenario of a study and draw its comparison figures")
    srun.add_argument("study", type=Path)
    srun.add_argument("--out", type=Path, required=True, help="output folder")
    srun.add_argument("--progress", action="store_true", help="progress bar per run")
    srun.set_defaults(func=_cmd_study_run)

    demo = sub.add_parser("demo", help="run the default cell (driver, controller, monitor on the bus) "
                                       "through the demo scenario; writes the monitor's .rrd, a report "
                                       "and PNG figures")
    demo.add_argument("--cell", type=Path, default=DEFAULT_CELL, help="the cell (default: the default cell)")
    demo.add_argument("--scenario", type=Path, help="replace the robot's scenario (default: the cell's)")
    demo.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                      help="timing mode (default lockstep: deterministic, as fast as it computes)")
    demo.add_argument("--duration", type=float, help="run length [s] (default: the scenario's)")
    demo.add_argument("--out", type=Path, default=Path("out/demo"))
    demo.add_argument("--no-figures", action="store_true", help="skip PNG figures")
    demo.add_argument("--quiet", action="store_true", help="(accepted; the demo prints only a summary)")
    demo.set_defaults(func=_cmd_demo)

    from service.launcher import add_cell_commands

    add_cell_commands(sub)
    certs = sub.add_parser("certs", help="create the cell's CA and a key/certificate per identity "
                                         "(mutual TLS, security.transport: tls; needs openssl)")
    certs.add_argument("cell", type=Path)
    certs.add_argument("--force", action="store_true", help="replace the CA and every certificate")
    certs.set_defaults(func=_cmd_certs)

    host = sub.add_parser("host", help="this host's real-time settings (idle states, real-time throttling); "
                                       "--tune applies a cell's tuning (root), --restore puts it back")
    host.add_argument("--json", action="store_true", help="the settings as JSON")
    host.add_argument("--tune", action="store_true", help="apply the options below")
    host.add_argument("--halt-poll-us", type=float, default=1000.0,
                      help="haltpoll guest: poll this long before halting [µs] (default 1000)")
    host.add_argument("--rt-throttle", choices=("on", "off"),
                      help="real-time throttling (default: unchanged)")
    host.add_argument("--poll-idle-cpus", default="", help="comma-separated CPUs whose deeper idle states "
                                                          "are disabled (bare metal)")
    host.add_argument("--save", type=Path, default=Path("runs/host_saved.json"),
                      help="where --tune keeps the replaced values (default runs/host_saved.json)")
    host.add_argument("--restore", type=Path, help="write back the values a --tune saved")
    host.set_defaults(func=_cmd_host)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``phri`` console script."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except PhriError as exc:
        print(f"phri: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
