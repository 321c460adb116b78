"""The benchmark driver: test sets x solvers, closed-loop runs, report files.

``wbqp bench`` calls :func:`cli_main`; scripts call :func:`run_benchmark`.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .config import FULL, QUICK, SETS, BenchConfig
from .metrics import Tally
from .sets import TestSet, capture_real_set, random_set
from .solvers import REFERENCE, make_solver, solver_names

DEFAULT_OUT = Path("benchmarks/results")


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
        :meth:`~wbqp.bench.metrics.Tally.summary`).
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
) -> dict[str, Any]:
    """Run the benchmark and write ``REPORT.md`` and ``results.json`` into ``out_dir``.

    Args:
        config: Sizes (:data:`~wbqp.bench.config.QUICK`, :data:`~wbqp.bench.config.FULL`).
        out_dir: Output directory (created).
        sets: Test sets to run (:data:`~wbqp.bench.config.SETS`).
        solvers: Solver names (default: every installed one); the reference is always run
            on the random and real sets.
        progress: Progress bars (default: when stderr is a terminal).

    Returns:
        The results (what ``results.json`` holds).

    Raises:
        ValueError: on an unknown set or solver name.
    """
    from .closed_loop import run_closed_loop
    from .report import environment, write_report

    unknown = [s for s in sets if s not in SETS]
    if unknown:
        raise ValueError(f"unknown set(s) {unknown} (known: {', '.join(SETS)})")
    names = _selected(solvers)
    show = sys.stderr.isatty() if progress is None else progress
    started = time.perf_counter()
    results: dict[str, Any] = {
        "environment": environment(),
        "config": asdict(config),
        "sets": {},
        "closed_loop": {},
    }
    if "random" in sets:
        for n, steps, warmup in config.random_cases:
            test_set = random_set(n, steps, warmup, config.seed)
            results["sets"][test_set.key] = bench_set(test_set, names, config, show)
    if "real" in sets:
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
        results["sets"]["real"] = bench_set(real, names, config, show)
    if "closed-loop" in sets:
        loop_names = [n for n in config.closed_loop_solvers if n in names]
        for name in loop_names:
            split = name == "hqp-proxqp-warm"
            results["closed_loop"][name] = run_closed_loop(name, config, show, split)
        duration_text = "scenario duration" if config.duration_s is None else config.duration_s
        results["closed_loop_title"] = (
            f"{config.scenario} on the ideal plant (KinematicPlant), {duration_text} s"
            if config.duration_s is not None
            else f"{config.scenario} on the ideal plant (KinematicPlant), whole scenario"
        )
    if "ik" in sets:
        from .ik_set import capture_ik_set, run_ik_loop

        bar = Progress(show, config.ik_ticks, "ik capture")
        ik = capture_ik_set(config.ik_ticks, min(config.ik_ticks // 10, 50), bar.update)
        bar.close()
        results["sets"]["ik"] = bench_set(ik, names, config, show)
        results["ik_loop"] = {
            name: run_ik_loop(name, config, config.ik_ticks)
            for name in config.ik_loop_solvers
            if name in names
        }
    results["wall_time_s"] = time.perf_counter() - started
    write_report(results, out_dir)
    return results


def cli_main(args: argparse.Namespace) -> int:
    """``wbqp bench``: run, write the files, print where they are."""
    config = QUICK if args.quick else FULL
    try:
        run_benchmark(
            config,
            args.out,
            sets=tuple(args.sets or SETS),
            solvers=args.solvers,
            progress=False if args.quiet else None,
        )
    except ValueError as exc:
        print(f"wbqp bench: error: {exc}", file=sys.stderr)
        return 2
    print(f"report written to {Path(args.out) / 'REPORT.md'} and results.json")
    return 0
