"""The benchmark driver: test sets x solvers, closed-loop runs, report files.

``wbqp bench`` calls :func:`cli_main`; scripts call :func:`run_benchmark`. The independent
units of a run (each random set, the real set, each closed-loop run, the ik set, each ik
loop, each scenario set, the cold start, the PyBullet run) are the jobs of one
:func:`wbqp.campaign.run_campaign`
(:func:`bench_job`); a set is one unit because its solvers are interleaved problem by
problem (fair ratios, meaningful warm starts). By default one worker process runs them one
after the other, so that the timings are taken as they were in one process; with more
workers (or a Dask cluster) units run concurrently, and the report says so.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from ..campaign import Job, run_campaign
from .config import FULL, QUICK, SETS, BenchConfig
from .metrics import Tally
from .sets import TestSet, capture_real_set, random_set
from .solvers import REFERENCE, make_solver, solver_names
from .targets import SOLVER as TARGET_SOLVER
from .targets import evaluate

DEFAULT_OUT = Path("benchmarks/results")
SPLIT_SOLVERS = ("hqp-proxqp-warm", "projection")
"""The closed-loop runs whose tick is split (kinematics and rows, solve, rest)."""


class Progress:
    """A tqdm bar on a terminal; nothing otherwise."""

    def __init__(self, show: bool, total: int, desc: str) -> None:
        self._bar: Any = None
        if show:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit="tick", leave=False)

    def update(self, count: int = 1) -> None:
        """Advance by ``count``."""
        if self._bar is not None:
            self._bar.update(count)

    def close(self) -> None:
        """Remove the bar."""
        if self._bar is not None:
            self._bar.close()


def bench_set(
    test_set: TestSet, names: Sequence[str], config: BenchConfig, show: bool
) -> dict[str, Any]:
    """Solve every problem of a set with every solver (interleaved) and summarise.

    Args:
        test_set: The problems.
        names: Solver names; the reference (if installed) is added when missing.
        config: Weights of the weighted QP.
        show: Show a progress bar.

    Returns:
        ``{"title", "info", "level_labels", "solvers": {name: row}}`` (see
        :meth:`~wbqp.bench.metrics.Tally.summary`) and the set's ``extra`` entries.
    """
    solvers = [make_solver(name, config) for name in names]
    columns = len(test_set.level_labels)
    tallies = [Tally(s.name, columns) for s in solvers]
    bar = Progress(show, len(test_set.problems), test_set.key)
    for problem in test_set.problems:
        for solver, tally in zip(solvers, tallies):
            if not solver.applies(problem):
                tally.skip()
                continue
            outcome = solver.solve(problem)
            tally.add(problem, outcome.x, outcome.seconds, outcome.status)
        bar.update()
    bar.close()
    reference = next((t for t in tallies if t.name == REFERENCE), None)
    rows = {}
    for tally in tallies:
        if tally.attempted:
            rows[tally.name] = tally.summary(reference, test_set.warmup)
    base = rows.get(REFERENCE, {}).get("median_us")
    for row in rows.values():
        row["ratio"] = row["median_us"] / base if base else None
    return {
        "title": test_set.title,
        "info": test_set.info,
        "level_labels": list(test_set.level_labels),
        "solvers": rows,
        **test_set.extra,
    }


def _selected(solvers: Sequence[str] | None) -> list[str]:
    known = solver_names()
    if not solvers:
        return known
    unknown = [s for s in solvers if s not in known]
    if unknown:
        raise ValueError(f"unknown solver(s) {unknown} (known: {', '.join(known)})")
    chosen = list(solvers)
    if REFERENCE in known and REFERENCE not in chosen:
        chosen.insert(0, REFERENCE)  # the gaps and ratios need it
    return chosen


def run_benchmark(
    config: BenchConfig,
    out_dir: str | Path = DEFAULT_OUT,
    sets: Sequence[str] = SETS,
    solvers: Sequence[str] | None = None,
    progress: bool | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark and write ``REPORT.md`` and ``results.json`` into ``out_dir``.

    Args:
        config: Sizes (:data:`~wbqp.bench.config.QUICK`, :data:`~wbqp.bench.config.FULL`).
        out_dir: Output directory (created).
        sets: Test sets to run (:data:`~wbqp.bench.config.SETS`).
        solvers: Solver names (default: every installed one); the reference is always run
            on the random and real sets.
        progress: Progress bars (default: when stderr is a terminal): per tick with one
            worker, else one bar over the finished units.
        workers: Local worker processes running the units (:func:`bench_job`); ``None``:
            1 (one unit at a time: timings as comparable as in one process), ``0``: in this
            process. More run units concurrently on shared cores (the report says so).
        scheduler: A Dask scheduler's address: the cluster runs the units (``workers``
            must then be ``None``).

    Returns:
        The results (what ``results.json`` holds); ``"failed"`` maps the key of each unit
        that raised to its error, ``"skipped"`` the key of each scenario set whose scenario
        does not exist (yet) to why.

    Raises:
        ValueError: on an unknown set or solver name, or a bad ``workers``.
        wbqp.errors.ClusterUnavailable: when the scheduler cannot be used.
    """
    from .report import environment, write_report

    unknown = [s for s in sets if s not in SETS]
    if unknown:
        raise ValueError(f"unknown set(s) {unknown} (known: {', '.join(SETS)})")
    if scheduler is not None and workers is not None:
        raise ValueError(
            f"workers={workers} and scheduler={scheduler!r} exclude each other: the "
            "scheduler's cluster has its own workers"
        )
    if scheduler is None and workers is None:
        workers = 1
    names = _selected(solvers)
    show = sys.stderr.isatty() if progress is None else progress
    per_tick = show and scheduler is None and workers in (0, 1)
    started = time.perf_counter()
    results: dict[str, Any] = {
        "environment": environment(),
        "config": asdict(config),
        "sets": {},
        "closed_loop": {},
    }
    jobs = bench_jobs(config, sets, names, per_tick)
    skipped = skipped_scenarios(config) if "scenarios" in sets else {}
    rows = run_campaign(
        bench_job,
        jobs,
        workers=workers,
        scheduler=scheduler,
        progress=show and not per_tick,
        desc="bench units",
    )
    info = rows.info
    results["campaign"] = {
        "description": info.describe(),
        "concurrent": info.concurrent,
        "engine": info.engine,
        "slots": info.slots,
        "scheduler": info.scheduler,
        "unit_seconds": dict(zip([j.key for j in jobs], info.job_seconds)),
    }
    if "ik" in sets:
        results["ik_loop"] = {}
    failed = {}
    for job, row in zip(jobs, rows):
        if "error" in row:
            failed[job.key] = f"{row['error']['type']}: {row['error']['message']}"
            continue
        unit, name = job.params["unit"], job.params.get("solver")
        if unit == "closed-loop":
            results["closed_loop"][name] = row["result"]
        elif unit == "ik-loops":
            results["ik_loop"].update(row["result"])
        elif unit == "cold-start":
            results["cold_start"] = row["result"]
        elif unit == "bullet":
            results["bullet"] = row["result"]
        else:
            results["sets"][row["set"]] = row["result"]
    if "closed-loop" in sets:
        duration_text = "scenario duration" if config.duration_s is None else config.duration_s
        results["closed_loop_title"] = (
            f"{config.scenario} on the ideal plant (KinematicPlant), {duration_text} s"
            if config.duration_s is not None
            else f"{config.scenario} on the ideal plant (KinematicPlant), whole scenario"
        )
    if failed:
        results["failed"] = failed
    if skipped:
        results["skipped"] = skipped
    results["wall_time_s"] = time.perf_counter() - started
    results["targets"] = evaluate(results)
    write_report(results, out_dir)
    return results


def bench_jobs(
    config: BenchConfig, sets: Sequence[str], names: Sequence[str], bars: bool = False
) -> list[Job]:
    """The independent units of a run, in report order (jobs of :func:`bench_job`).

    Args:
        config: Sizes.
        sets: Test sets to run.
        names: Solver names (the reference included).
        bars: Per-tick progress bars inside the units (one worker on a terminal).
    """
    common = {"config": asdict(config), "solvers": list(names), "bars": bars}
    jobs = []
    if "random" in sets:
        for n, steps, warmup in config.random_cases:
            params = {**common, "unit": "random", "case": [n, steps, warmup]}
            jobs.append(Job(f"random/n{n}", config.seed, params))
    if "real" in sets:
        jobs.append(Job("real", config.seed, {**common, "unit": "real"}))
    if "closed-loop" in sets:
        for name in (n for n in config.closed_loop_solvers if n in names):
            params = {**common, "unit": "closed-loop", "solver": name}
            jobs.append(Job(f"closed-loop/{name}", config.seed, params))
    if "ik" in sets:
        jobs.append(Job("ik/set", config.seed, {**common, "unit": "ik"}))
        loop_solvers = [n for n in config.ik_loop_solvers if n in names]
        if loop_solvers:
            params = {**common, "unit": "ik-loops", "loop_solvers": loop_solvers}
            jobs.append(Job("ik/loops", config.seed, params))
    if "scenarios" in sets:
        skipped = skipped_scenarios(config)
        for name in (n for n in config.scenario_sets if f"scenario/{n}" not in skipped):
            params = {**common, "unit": "scenario", "scenario": name}
            jobs.append(Job(f"scenario/{name}", config.seed, params))
    if "cold-start" in sets:
        jobs.append(Job("cold-start", config.seed, {**common, "unit": "cold-start"}))
    if "bullet" in sets:
        jobs.append(Job("bullet", config.seed, {**common, "unit": "bullet"}))
    return jobs


def skipped_scenarios(config: BenchConfig) -> dict[str, str]:
    """``{"scenario/<name>": why}`` for each scenario set whose scenario does not exist."""
    from .scenario_set import scenario_available

    found = {f"scenario/{n}": scenario_available(n) for n in config.scenario_sets}
    return {key: why for key, why in found.items() if why is not None}


def bench_job(job: Job) -> dict[str, Any]:
    """Run one unit of :func:`bench_jobs` (in a worker process); ``{"result", "set"}``.

    The result is a set's entry (:func:`bench_set`; ``"set"``: its key; a scenario set:
    :func:`~wbqp.bench.scenario_set.capture_scenario_set`), a closed-loop run
    (:func:`~wbqp.bench.closed_loop.run_closed_loop`), the ik loops
    (:func:`~wbqp.bench.ik_set.run_ik_loops`, interleaved), the cold start
    (:func:`~wbqp.bench.cold_start.measure_cold_start`) or the PyBullet run
    (:func:`~wbqp.bench.bullet_loop.bullet_loop`).
    """
    p = job.params
    config = config_from_dict(p["config"])
    names, show, unit = p["solvers"], bool(p["bars"]), p["unit"]
    if unit == "random":
        n, steps, warmup = p["case"]
        test_set = random_set(n, steps, warmup, job.seed)
        return {"set": test_set.key, "result": bench_set(test_set, names, config, show)}
    if unit == "real":
        from ..scenario import load_scenario

        scenario = load_scenario(config.scenario)
        duration = scenario.duration if config.duration_s is None else config.duration_s
        bar = Progress(show, round(duration / scenario.dt), "capture")
        real = capture_real_set(
            config.scenario,
            config.duration_s,
            config.capture_window,
            config.capture_period,
            bar.update,
        )
        bar.close()
        return {"set": "real", "result": bench_set(real, names, config, show)}
    if unit == "closed-loop":
        from .closed_loop import run_closed_loop

        name = p["solver"]
        return {
            "result": run_closed_loop(
                name, config, show, name in SPLIT_SOLVERS, same_tick=name == TARGET_SOLVER
            )
        }
    if unit == "scenario":
        return _scenario_unit(p["scenario"], names, config, show)
    if unit == "cold-start":
        from .cold_start import measure_cold_start

        return {"result": measure_cold_start(config.scenario, config.cold_start_runs)}
    if unit == "bullet":
        from .bullet_loop import bullet_loop

        return {
            "result": bullet_loop(
                config.scenario,
                config.bullet_period,
                config.bullet_substeps,
                config.bullet_duration_s,
            )
        }
    from .ik_set import capture_ik_set, run_ik_loops

    if unit == "ik":
        bar = Progress(show, config.ik_ticks, "ik capture")
        ik = capture_ik_set(config.ik_ticks, min(config.ik_ticks // 10, 50), bar.update)
        bar.close()
        return {"set": "ik", "result": bench_set(ik, names, config, show)}
    if unit == "ik-loops":
        bar = Progress(show, config.ik_ticks, "ik loops")
        loops = run_ik_loops(
            p["loop_solvers"], config, config.ik_ticks, bar.update, same_tick=[TARGET_SOLVER]
        )
        bar.close()
        return {"result": loops}
    raise ValueError(f"unknown bench unit {unit!r}")


def _scenario_unit(
    name: str, names: Sequence[str], config: BenchConfig, show: bool
) -> dict[str, Any]:
    """The set of scenario ``name`` (captured, both solvers timed), solved by ``names``."""
    from ..scenario import load_scenario
    from .scenario_set import SOLVERS as TIMED
    from .scenario_set import capture_scenario_set, scenario_duration

    scenario = load_scenario(name)
    duration = scenario_duration(config, name, scenario.duration)
    bar = Progress(show, len(TIMED) * max(1, round(duration / scenario.dt)), f"{name} runs")
    test_set = capture_scenario_set(
        name, duration, config.scenario_window, config.scenario_period, bar.update
    )
    bar.close()
    return {"set": test_set.key, "result": bench_set(test_set, names, config, show)}


def config_from_dict(data: dict[str, Any]) -> BenchConfig:
    """The :class:`BenchConfig` of ``asdict(config)`` after a JSON round trip (lists: tuples)."""

    def tuples(value: Any) -> Any:
        return tuple(tuples(v) for v in value) if isinstance(value, list) else value

    return BenchConfig(**{f.name: tuples(data[f.name]) for f in fields(BenchConfig)})


def cli_main(args: argparse.Namespace) -> int:
    """``wbqp bench``: run, write the files, print where they are.

    SIGINT and SIGTERM abandon the run (no file is written): the pending units are
    cancelled, the worker processes terminated, and ``wbqp`` exits with 130 or 143.
    """
    config = QUICK if args.quick else FULL
    if args.workers is not None and args.scheduler is not None:
        print(
            "wbqp bench: error: --workers and --scheduler exclude each other (the cluster's "
            "workers run the units)",
            file=sys.stderr,
        )
        return 2
    from ..interrupts import RaiseOnSignals

    try:
        with RaiseOnSignals():  # SIGINT, SIGTERM: the workers end with the command
            results = run_benchmark(
                config,
                args.out,
                sets=tuple(args.sets or SETS),
                solvers=args.solvers,
                progress=False if args.quiet else None,
                workers=args.workers,
                scheduler=args.scheduler,
            )
    except ValueError as exc:
        print(f"wbqp bench: error: {exc}", file=sys.stderr)
        return 2
    print(f"report written to {Path(args.out) / 'REPORT.md'} and results.json")
    for key, error in results.get("failed", {}).items():
        print(f"wbqp bench: error: unit {key} failed: {error}", file=sys.stderr)
    return 2 if results.get("failed") else 0
