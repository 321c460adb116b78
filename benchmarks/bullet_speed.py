"""The PyBullet exchange: wall time per simulated second, where it goes, and the outcome.

    PYTHONPATH=. python benchmarks/bullet_speed.py [--quick] [--only N] [--cpu]
        [--profile N] [--report FILE]
    PYTHONPATH=. python benchmarks/bullet_speed.py --scenario NAME [--scenario NAME] [--cpu]

One whole run of the default scenario per configuration (stage-1 period, physics steps per
stage-1 tick, integration, solver), as ``wbqp run object_exchange --plant bullet`` runs it.
Per stage-1 tick it splits the time (:data:`PARTS`): stage 1, stage 2 (at every physics
step), the physics (PyBullet and the plant's pads, all the tick's steps), the record row,
the phase supervisor, the object feedback and the rest of the loop; and checks the issue's
acceptance: tips 1, 2 force RMS while all four touch (after 0.2 s), the object's motion,
tips 3, 4 holding at the end. ``--profile N`` then profiles one more default run:
cProfile's N top functions (own time). Times are means over the ticks of one run each, on
a machine shared with other jobs: compare the rows of one report, not absolute times
across reports; ``--cpu`` counts the process's CPU time instead of the wall clock (steadier
when other jobs share the cores). ``--scenario NAME`` runs bundled scenarios instead, whole,
at their own ``[bullet]`` settings, with both solvers: the same split per simulated second,
the outcome, and what PyBullet alone takes to step the same world as many times with no
torque written.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wbqp.bench.bullet_loop import PARTS, timed_run
from wbqp.scenario import load_scenario
from wbqp.summary import object_motion


@dataclass(frozen=True)
class Config:
    label: str
    stage1_period: float
    substeps: int
    integration: str = "implicit"
    solver: str = "hqp"


CONFIGS = (
    Config("default: stage 1 every 10 ms, 5 physics steps of 2 ms", 0.01, 5),
    Config("the same, projection law", 0.01, 5, solver="projection"),
    Config("stage 1 every 6 ms, 3 steps of 2 ms", 0.006, 3),
    Config("stage 1 every 2 ms (the paper's), 1 step", 0.002, 1),
    Config("stage 1 every 2 ms, 8 explicit steps of 0.25 ms", 0.002, 8, "explicit"),
    Config("stage 1 every 2 ms, 8 implicit steps of 0.25 ms", 0.002, 8),
    Config("stage 1 every 2 ms, 32 explicit steps of 62.5 us (converged)", 0.002, 32, "explicit"),
)


def run(
    config: Config, profile: cProfile.Profile | None = None, cpu: bool = False
) -> dict[str, Any]:
    """One run of the exchange at ``config``: the split and the exchange's acceptance."""
    scenario = load_scenario("object_exchange")
    bullet = dict(scenario["bullet"])
    bullet.update(
        stage1_period=config.stage1_period,
        substeps=config.substeps,
        integration=config.integration,
    )
    data = {**scenario.data, "bullet": bullet}
    scenario = type(scenario)(scenario.name, scenario.path, data)
    record, wall, totals, _ = timed_run(scenario, config.solver, profile, cpu)
    ticks = len(record)
    active = record["contact_active"]
    four = active.all(axis=1) & (record["t"] > 0.2)
    error = record["force"][four, :2] - record["force_ref"][four, :2]
    distance, angle = object_motion(record["object_pose"])
    return {
        "config": config,
        "error": record.meta.get("error"),
        "wall_per_s": wall / float(record["t"][-1]),
        "split_ms": {part: total / ticks * 1e3 for part, total in totals.items()},
        "shares": [totals["stage 1"] / wall, 1.0 - totals["stage 1"] / wall],
        "force_rms": float(np.sqrt(np.mean(error**2, axis=0)).max()),
        "motion": (distance, angle),
        "holding": active[-1].tolist() == [False, False, True, True]
        and bool((record["force"][-1, 2:] > 1.0).all()),
    }


def table(results: list[dict[str, Any]], cpu: bool = False) -> str:
    lines = [
        f"| configuration | {'CPU' if cpu else 'wall'} / simulated s | per stage-1 tick (ms): "
        + ", ".join(PARTS)
        + " | stage 1 / the rest | tips 1, 2 force RMS (N) | object motion (mm, rad) "
        "| completes |",
        "|---|---:|---|---|---:|---|---|",
    ]
    for r in results:
        c: Config = r["config"]
        shares = " / ".join(f"{100 * x:.0f} %" for x in r["shares"])
        split = ", ".join(f"{r['split_ms'][part]:.2f}" for part in PARTS)
        outcome = "yes" if r["error"] is None and r["holding"] else (
            r["error"]["type"] if r["error"] else "no"
        )  # fmt: skip
        lines.append(
            f"| {c.label} | **{r['wall_per_s']:.2f}** | {split} | {shares} | "
            f"{r['force_rms']:.4f} | {r['motion'][0] * 1e3:.3f}, {r['motion'][1]:.4f} | "
            f"{outcome} |"
        )
    return "\n".join(lines)


def scenario_table(names: list[str], solvers: list[str], cpu: bool = False) -> str:
    """Whole runs of bundled scenarios on PyBullet: seconds per simulated second, split."""
    lines = [
        f"| scenario | stage 1 | simulated s | outcome | {'CPU' if cpu else 'wall'} / "
        "simulated s | per simulated s: " + ", ".join(PARTS) + " | PyBullet alone, the "
        "same steps with no torque (s / simulated s) |",
        "|---|---|---:|---|---:|---|---:|",
    ]
    for name in names:
        for solver in solvers:
            record, wall, totals, bare = timed_run(load_scenario(name), solver, cpu=cpu, bare=True)
            simulated = float(record["t"][-1])
            error = record.meta.get("error")
            outcome = "completes" if error is None else f"{error['type']} at {error['time']:.2f} s"
            split = ", ".join(f"{totals[part] / simulated:.3f}" for part in PARTS)
            assert bare is not None
            lines.append(
                f"| {name} | {solver} | {simulated:.2f} | {outcome} | **{wall / simulated:.2f}** "
                f"| {split} | {bare / simulated:.3f} |"
            )
            print(lines[-1], flush=True)
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the default configuration only")
    parser.add_argument("--only", type=int, action="append", metavar="N",
                        help="only configuration N (0: the default; 3: stage 1 every 2 ms, "
                        "1 step), repeatable")  # fmt: skip
    parser.add_argument("--cpu", action="store_true",
                        help="time with the process's CPU time, not the wall clock")  # fmt: skip
    parser.add_argument("--profile", type=int, default=0, metavar="N",
                        help="cProfile's N top functions of the default run")  # fmt: skip
    parser.add_argument("--report", type=Path, help="also write the table (markdown) here")
    parser.add_argument("--scenario", action="append", metavar="NAME",
                        help="instead: whole runs of this bundled scenario at its own "
                        "[bullet] settings, both solvers (repeatable)")  # fmt: skip
    args = parser.parse_args()
    if args.scenario:
        text = scenario_table(args.scenario, ["hqp", "projection"], args.cpu)
        print()
        print(text)
        if args.report:
            args.report.write_text(
                "# Scenarios on PyBullet: wall time and where it goes\n\n"
                f"`python benchmarks/bullet_speed.py --scenario ...`, one run per row, "
                f"{_cpu()}.\n\n{text}\n"
            )
        return
    results = []
    configs: tuple[Config, ...] = CONFIGS[:1] if args.quick else CONFIGS
    if args.only:
        configs = tuple(CONFIGS[i] for i in args.only)
    for config in configs:
        results.append(run(config, cpu=args.cpu))
        print(table(results[-1:], args.cpu).splitlines()[-1], flush=True)
    text = table(results, args.cpu)
    print()
    print(text)
    if args.profile:  # a run of its own: profiling slows it down
        profile = cProfile.Profile()
        run(CONFIGS[0], profile)
        stream = io.StringIO()
        pstats.Stats(profile, stream=stream).sort_stats("tottime").print_stats(args.profile)
        print("\ncProfile of the default configuration (own time):")
        print(stream.getvalue())
    if args.report:
        header = (
            "# The PyBullet exchange: wall time and where it goes\n\n"
            f"`python benchmarks/bullet_speed.py{' --cpu' if args.cpu else ''}`, one run per "
            f"row, {_cpu()}. Means per stage-1 tick of "
            f"{'CPU time' if args.cpu else 'wall time'}: stage 1 (`Controller.step`), stage 2 "
            "(`Stage2Controller` at every physics step), physics (the plant's steps, sensing, "
            "sync and measurement), the record row, the phase supervisor, the object feedback "
            "and the rest of the loop. Acceptance (issue 6): force RMS <= 0.1 N, motion < 2 mm "
            "and 0.02 rad, wall <= 0.5 s per simulated s.\n\n"
        )
        args.report.write_text(header + text + "\n")


def _cpu() -> str:
    """The processor's model name and the number of cores, as Linux tells them."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        model = next(line.split(":", 1)[1].strip() for line in lines if "model name" in line)
    except (OSError, StopIteration):
        model = platform.processor() or platform.machine()
    return f"{model}, {os.cpu_count()} cores"


if __name__ == "__main__":
    main()
