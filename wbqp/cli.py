"""The ``wbqp`` command."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import WbqpError

PLANT_NAMES = ("bullet", "kinematic")  # wbqp.plants.PLANTS, without importing the plants


def _model(args: argparse.Namespace) -> int:
    import warnings

    from .model.loading import describe_model, load_robot
    from .model.robot import Robot

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot, loaded = load_robot(
            Robot,
            args.robot,
            profile=None if args.raw else "auto",
            load_collision=not args.no_collision,
            free_flyer=True if args.free_flyer else None,
        )
    for warning in caught:
        print(f"wbqp: warning: {warning.message}", file=sys.stderr)
    print(describe_model(robot, loaded))
    print()
    print(robot.summary())
    if args.robot == "planar_bimanual" and robot.fingertips:
        from .model.case_study import case_grasp, case_start_configuration
        from .model.state import SystemState

        grasp = case_grasp(robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
        q = case_start_configuration()
        eta = grasp.initial_eta(q, np.eye(3), np.zeros(3))
        state = SystemState.create(q, eta, np.full(4, 2.0 / 5e4))
        kinematics = grasp.evaluate(state)
        rows = grasp.rows()
        J = kinematics.jacobian[rows]
        G_T = kinematics.grasp_transpose[rows][:, list(grasp.twist_rows)]
        kind = grasp.classify(state)
        rank = int(np.linalg.matrix_rank(J, tol=1e-9))
        print()
        print("case-study start grasp (tips 1, 2 fixed, tips 3, 4 sliding; planar x, y, yaw):")
        print(f"  q~ = [q; eta_free]: {grasp.n} variables ({robot.nv} joints + {grasp.n_eta} eta)")
        print(f"  J~: {J.shape[0]} x {J.shape[1]}, rank {rank}")
        print(f"  G:  {G_T.shape[1]} x {G_T.shape[0]}")
        print(f"  redundancy degree (n - rank J~): {J.shape[1] - rank}")
        print(f"  per-finger redundancy dim null([J_F_i J_eta_i]): {kind.finger_redundancy}")
        print(f"  classification: {kind.label}")
    return 0


def _robots(args: argparse.Namespace) -> int:
    from .model import erd
    from .model.loading import loadable_robots

    entries = loadable_robots()
    profiles = [e for e in entries if e.kind == "profile"]
    urdfs = [e for e in entries if e.kind != "profile"]
    width = max([len(e.name) for e in entries] + [8]) + 2
    print("Robot profiles (robots/<name>.toml; Robot.load(name) applies the profile):")
    for entry in profiles:
        print(f"  {entry.name:<{width}}{entry.source}")
        if entry.description:
            print(f"  {'':<{width}}{entry.description}")
    version = erd.version()
    if version is None or not erd.is_installed():
        print(f"example-robot-data: not installed (pip install {erd.DISTRIBUTION})")
        return 0
    share = erd.package_dirs()[0] if erd.package_dirs() else None
    print()
    print(
        f"example-robot-data {version} URDFs ({len(urdfs)}; Robot.load(name) loads the bare "
        f"URDF, fixed base; files under {share}):"
    )
    for entry in urdfs:
        mark = " *" if entry.shadowed else ""
        shown = entry.path.relative_to(share) if share is not None else entry.path
        print(f"  {entry.name + mark:<{width}}{shown}")
    if any(e.shadowed for e in urdfs):
        print("  * also a profile: Robot.load(name, profile=None) / wbqp model NAME --raw")
    return 0


def _scenarios(args: argparse.Namespace) -> int:
    from .scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        print(f"{name:<24} {load_scenario(name)['scenario']['description']}")
    return 0


def _run(args: argparse.Namespace) -> int:
    """``wbqp run``: check the arguments and outputs, run, write, summarize.

    SIGINT and SIGTERM: while the arguments are checked and the controller starts up they
    abandon the command (nothing is written); from then on they end the run after the tick
    in progress (:func:`wbqp.simulate` with ``stop_on_signal``; before its first tick if
    they came earlier), and the record up to there is written and summarized (a signal
    that comes while the outputs are written waits for them). The exit status is then 130
    (SIGINT) or 143 (SIGTERM).
    """
    from .interrupts import RaiseOnSignals, StopSignals, exit_status, signal_name

    with RaiseOnSignals():
        out, plots = _output_paths(args)
        prepared = _prepare_run(args)
        with StopSignals() as stop:
            record, scenario = _simulate(args, *prepared)
            status = _report_run(args, record, scenario, out, plots)
    if stop.received is None or status != 0:
        return status
    if "interrupted" not in record.meta:  # it came after the last tick
        print(
            f"wbqp: {signal_name(stop.received)} received after the run; its outputs were "
            "completed first",
            file=sys.stderr,
        )
    return exit_status(stop.received)


def _output_paths(args: argparse.Namespace) -> tuple[Path | None, Path | None]:
    """The record file and the figures folder a run will write, checked before it starts."""
    from ._paths import output_dir, output_file

    out = output_file("--out", args.out, ".npz") if args.out is not None else None
    plots = output_dir("--plots", args.plots) if args.plots is not None else None
    return out, plots


def _prepare_run(args: argparse.Namespace) -> tuple[Any, Any, Any, Any]:
    """Scenario, controller, plant and object feedback of ``wbqp run``; arguments checked."""
    from .scenario import load_scenario
    from .simulation import DURATION, MAX_TICKS, TICK_CAP, prepare_run, tick_count

    if args.duration is not None:
        DURATION.check("--duration", args.duration)
    if args.max_ticks is None:
        args.max_ticks = MAX_TICKS
    TICK_CAP.check("--max-ticks", args.max_ticks)
    if args.plant not in PLANT_NAMES:
        from .errors import UnknownPlant

        raise UnknownPlant(args.plant, PLANT_NAMES)
    scenario = load_scenario(args.scenario).for_plant(args.plant)
    duration = scenario.duration if args.duration is None else args.duration
    # refused now, not after the start-up
    tick_count(duration, scenario.dt, args.max_ticks, ("--duration", "--max-ticks"))
    controller, plant, feedback = prepare_run(scenario, args.solver, args.backend, args.plant)
    return scenario, controller, plant, feedback


def _simulate(
    args: argparse.Namespace, scenario: Any, controller: Any, plant: Any, feedback: Any
) -> tuple[Any, Any]:
    """Run the closed loop (SIGINT/SIGTERM end it cleanly); returns the record, scenario."""
    from .simulation import simulate

    viewer = None
    try:
        if args.view:
            from .viewer import Viewer

            viewer = Viewer(controller.grasp.robot, scenario.data, rate_hz=30.0)
        record = simulate(
            scenario,
            controller,
            plant,
            args.duration,
            progress=False if args.quiet else None,
            on_record=viewer.on_record() if viewer else None,
            on_measurement=feedback,
            max_ticks=args.max_ticks,
            stop_on_signal=True,
            on_controller_error="stop",
        )
    finally:
        if viewer is not None:
            viewer.close()
        close = getattr(plant, "close", None)
        if close is not None:
            close()
    return record, scenario


def _report_run(
    args: argparse.Namespace, record: Any, scenario: Any, out: Path | None, plots: Path | None
) -> int:
    """Write the record and figures, print the summary; the exit status (0 or 2)."""
    from .summary import format_summary, summarize

    error = record.meta.get("error")
    interrupted = record.meta.get("interrupted")
    if len(record) == 0:
        if error is not None:
            print(f"wbqp: error: {error['type']}: {error['message']}", file=sys.stderr)
            return 2
        what = interrupted["signal"] if interrupted is not None else "a signal"
        print(
            f"wbqp: interrupted by {what} before the first tick: nothing written", file=sys.stderr
        )
        return 0
    if out is not None:
        print(f"record written to {record.save(out)}")
    if plots is not None:
        from .plots import plot_paper_figures

        for path in plot_paper_figures(record, plots):
            print(f"figure written to {path}")
    title = f"{scenario.name}: {args.solver}" + (
        f" ({args.backend})" if args.solver == "hqp" else ""
    )
    if args.plant != "kinematic":
        title += f" on {args.plant}"
    print(format_summary(summarize(record), title))
    end = float(record["t"][-1])
    if error is not None:
        print(
            f"wbqp: error: {error['type']} at t = {error['time']:.4f} s: {error['message']} "
            f"(record kept up to t = {end:.4f} s)",
            file=sys.stderr,
        )
        return 2
    if interrupted is not None:
        kept = "the record up to there is written" if out is not None else "no --out: no record"
        print(
            f"wbqp: interrupted by {interrupted['signal']}: the run stopped after the tick "
            f"ending at t = {end:.4f} s; {kept}",
            file=sys.stderr,
        )
    return 0


def _replay(args: argparse.Namespace) -> int:
    from ._validate import Field

    Field("number", exclusive_minimum=0.0).check("--speed", args.speed)
    from .viewer import export_html, replay

    if args.html:
        print(f"animation written to {export_html(args.file, args.html)}")
    else:
        replay(args.file, speed=args.speed, loop=not args.once)
    return 0


def _bench(args: argparse.Namespace) -> int:
    from .bench.run import cli_main

    return cli_main(args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``wbqp``."""
    parser = argparse.ArgumentParser(
        prog="wbqp",
        description="Prioritized kinematic control of redundant dual-arm/hand systems.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    model = sub.add_parser(
        "model", help="summarise a robot: joints, limits, couplings, locks, fingertips"
    )
    model.add_argument("robot", help="robot name (a profile or example-robot-data URDF)")
    model.add_argument(
        "--raw", action="store_true", help="the bare URDF, without the robot's profile"
    )
    model.add_argument(
        "--no-collision", action="store_true", help="skip the collision meshes (faster)"
    )
    model.add_argument("--free-flyer", action="store_true", help="add a free-flyer root joint")
    model.set_defaults(func=_model)
    robots = sub.add_parser("robots", help="list the robots that can be loaded")
    robots.set_defaults(func=_robots)
    scenarios = sub.add_parser("scenarios", help="list the bundled scenarios")
    scenarios.set_defaults(func=_scenarios)
    run = sub.add_parser("run", help="run a scenario in closed loop and summarize it")
    run.add_argument("scenario", help="bundled scenario name or path to a .toml file")
    run.add_argument("--solver", choices=("hqp", "projection"), default="hqp")
    run.add_argument("--backend", default="proxqp", help="QP backend of the hierarchy")
    run.add_argument(
        "--plant", default="kinematic", help="plant: kinematic (ideal) or bullet (PyBullet)"
    )
    run.add_argument("--duration", type=float, default=None, help="seconds (default: scenario)")
    run.add_argument(
        "--max-ticks",
        type=int,
        default=None,
        help="refuse a run of more ticks than this (default: 1000000)",
    )
    run.add_argument("--out", help="write the run record (.npz; the suffix is added when missing)")
    run.add_argument("--plots", help="write the paper's figures 5-9 (PNG) to this directory")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--view",
        action="store_true",
        help="show the run live in Meshcat (a server on 127.0.0.1; prints its URL)",
    )
    run.set_defaults(func=_run)
    replay = sub.add_parser("replay", help="play a run record in Meshcat, or export it as HTML")
    replay.add_argument("file", help="run record (.npz) written by wbqp run --out")
    replay.add_argument(
        "--html", metavar="OUT", help="write a self-contained HTML animation instead of serving it"
    )
    replay.add_argument("--speed", type=float, default=1.0, help="playback speed (live)")
    replay.add_argument("--once", action="store_true", help="play once, then exit (live)")
    replay.set_defaults(func=_replay)
    from .bench.config import SETS  # names only: the harness loads when the command runs

    bench = sub.add_parser("bench", help="benchmark the hierarchy solvers; write REPORT.md")
    bench.add_argument("--quick", action="store_true", help="fewer ticks (under 3 minutes)")
    bench.add_argument(
        "--set", dest="sets", action="append", choices=SETS, help="test set (repeatable)"
    )
    bench.add_argument(
        "--solver",
        dest="solvers",
        action="append",
        metavar="NAME",
        help="solver (repeatable; default: all installed, e.g. hqp-proxqp-warm, hqp-daqp, "
        "projection, weighted-daqp; the reference daqp-native always runs)",
    )
    bench.add_argument(
        "--out", default="benchmarks/results", help="output directory (benchmarks/results)"
    )
    bench.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes running the units (default 1: one at a time, timings "
        "comparable; more run concurrently and the report says so; 0: in this process)",
    )
    bench.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="run the units on the Dask cluster at ADDR (tcp://host:8786; pip install "
        "'wbqp[cluster]')",
    )
    bench.add_argument("--quiet", action="store_true", help="no progress bar")
    bench.set_defaults(func=_bench)
    _add_stress(sub)
    return parser


def _add_stress(sub: Any) -> None:
    """The ``wbqp stress`` subcommand."""
    from .faults import KINDS
    from .stress import PLANT_CHOICES

    stress = sub.add_parser(
        "stress", help="fault-injection campaigns of the bundled scenarios; write REPORT.md"
    )
    stress.add_argument(
        "--scenario", dest="scenarios", action="append", metavar="NAME",
        help="scenario (repeatable; default: every bundled scenario)",
    )  # fmt: skip
    stress.add_argument(
        "--fault", dest="faults", action="append", choices=KINDS, metavar="KIND",
        help=f"fault (repeatable; default: all of {', '.join(KINDS)})",
    )  # fmt: skip
    stress.add_argument(
        "--ticks", type=int, default=20000,
        help="run at least this many control ticks in all (whole runs; default 20000)",
    )  # fmt: skip
    stress.add_argument(
        "--plant", choices=PLANT_CHOICES, default="both",
        help="plant of the runs (default both; faults of the physics always run on bullet)",
    )  # fmt: skip
    stress.add_argument("--solver", choices=("hqp", "projection"), default="hqp")
    stress.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    stress.add_argument(
        "--workers", type=int, default=None, metavar="N",
        help="local worker processes (default: one per core; 0: in this process)",
    )  # fmt: skip
    stress.add_argument(
        "--scheduler", metavar="ADDR",
        help="run on the Dask cluster at ADDR (tcp://host:8786; pip install 'wbqp[cluster]')",
    )  # fmt: skip
    stress.add_argument(
        "--out", default="benchmarks/results/stress",
        help="report folder: REPORT.md, results.json, records/ of stopped runs",
    )  # fmt: skip
    stress.add_argument("--quiet", action="store_true", help="no progress bar")
    stress.set_defaults(func=_stress)


def _stress(args: argparse.Namespace) -> int:
    """``wbqp stress``: run the campaign, write its report, print its table."""
    from ._paths import output_dir
    from .faults import KINDS
    from .scenario import bundled_scenarios
    from .stress import run_stress

    out = output_dir("--out", args.out)
    scenarios = args.scenarios or list(bundled_scenarios())
    faults = args.faults or list(KINDS)
    table, (report, results) = run_stress(
        scenarios, faults, args.ticks, out, plant=args.plant, solver=args.solver,
        seed=args.seed, workers=args.workers, scheduler=args.scheduler,
        progress=not args.quiet and sys.stderr.isatty(),
    )  # fmt: skip
    print(report.read_text(encoding="utf-8"))
    print(f"report written to {report} and {results}")
    bad = sum(r["unhandled"] + r["nonfinite_commands"] for r in table)
    return 1 if bad else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wbqp`` console script."""
    import signal

    from .interrupts import Interrupted, exit_status, signal_name

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except WbqpError as exc:
        print(f"wbqp: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    except (Interrupted, KeyboardInterrupt) as exc:  # outside a run's ticks: nothing kept
        signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
        print(f"wbqp: interrupted by {signal_name(signum)}", file=sys.stderr)
        return exit_status(signum)
    except BrokenPipeError:  # the reader went away (`wbqp robots | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
