"""The PyBullet exchange: wall time per simulated second, where it goes, and the outcome.

    PYTHONPATH=. python benchmarks/bullet_speed.py [--quick] [--profile N] [--report FILE]

One whole run of the default scenario per configuration (stage-1 period, physics steps per
stage-1 tick, integration, solver), as ``wbqp run object_exchange --plant bullet`` runs it.
Per stage-1 tick it times ``Controller.step`` (stage 1), ``BulletPlant.apply`` (stage 2 and
PyBullet, all the tick's physics steps) and the rest of the loop (the record row, the phase
supervisor, the object feedback), and checks the issue's acceptance: tips 1, 2 force RMS
while all four touch (after 0.2 s), the object's motion, tips 3, 4 holding at the end.
``--profile N`` then profiles one more default run: cProfile's N top functions (own time).
Times are medians of one run each, on a machine shared with other jobs: compare the rows
of one report, not absolute times across reports.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wbqp.control import Controller
from wbqp.control.object_feedback import object_feedback_from_scenario
from wbqp.plants import make_plant
from wbqp.scenario import load_scenario
from wbqp.simulation import simulate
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


def _timed(function: Callable[..., Any], sink: list[float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        result = function(*args, **kwargs)
        sink.append(time.perf_counter() - start)
        return result

    return wrapper


def run(config: Config, profile: cProfile.Profile | None = None) -> dict[str, Any]:
    scenario = load_scenario("object_exchange")
    bullet = dict(scenario["bullet"])
    bullet.update(
        stage1_period=config.stage1_period,
        substeps=config.substeps,
        integration=config.integration,
    )
    data = {**scenario.data, "bullet": bullet}
    scenario = type(scenario)(scenario.name, scenario.path, data).for_plant("bullet")
    controller = Controller.from_scenario(scenario, solver=config.solver)
    stage_1: list[float] = []
    stage_2: list[float] = []
    with make_plant("bullet", scenario) as plant:
        plant.reset(controller.state.q)
        feedback = object_feedback_from_scenario(scenario, controller)
        controller.step = _timed(controller.step, stage_1)  # type: ignore[method-assign]
        plant.apply = _timed(plant.apply, stage_2)  # type: ignore[method-assign]
        if profile is not None:
            profile.enable()
        record = simulate(scenario, controller, plant, progress=False, on_measurement=feedback)
        if profile is not None:
            profile.disable()
    ticks = len(record)
    wall = float(record.meta["wall_time"])
    active = record["contact_active"]
    four = active.all(axis=1) & (record["t"] > 0.2)
    error = record["force"][four, :2] - record["force_ref"][four, :2]
    distance, angle = object_motion(record["object_pose"])
    rest = wall - sum(stage_1) - sum(stage_2)
    return {
        "config": config,
        "error": record.meta.get("error"),
        "wall_per_s": wall / float(record["t"][-1]),
        "stage_1_ms": float(np.median(stage_1)) * 1e3,
        "stage_2_ms": float(np.median(stage_2)) * 1e3,
        "rest_ms": rest / ticks * 1e3,
        "shares": [sum(stage_1) / wall, sum(stage_2) / wall, rest / wall],
        "force_rms": float(np.sqrt(np.mean(error**2, axis=0)).max()),
        "motion": (distance, angle),
        "holding": active[-1].tolist() == [False, False, True, True]
        and bool((record["force"][-1, 2:] > 1.0).all()),
    }


def table(results: list[dict[str, Any]]) -> str:
    lines = [
        "| configuration | wall / simulated s | per stage-1 tick: stage 1, stage 2 + "
        "PyBullet, rest (ms) | shares | tips 1, 2 force RMS (N) | object motion "
        "(mm, rad) | completes |",
        "|---|---:|---|---|---:|---|---|",
    ]
    for r in results:
        c: Config = r["config"]
        shares = " / ".join(f"{100 * x:.0f} %" for x in r["shares"])
        outcome = "yes" if r["error"] is None and r["holding"] else (
            r["error"]["type"] if r["error"] else "no"
        )  # fmt: skip
        lines.append(
            f"| {c.label} | **{r['wall_per_s']:.2f}** | {r['stage_1_ms']:.2f}, "
            f"{r['stage_2_ms']:.2f}, {r['rest_ms']:.2f} | {shares} | {r['force_rms']:.4f} | "
            f"{r['motion'][0] * 1e3:.3f}, {r['motion'][1]:.4f} | {outcome} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the default configuration only")
    parser.add_argument("--profile", type=int, default=0, metavar="N",
                        help="cProfile's N top functions of the default run")  # fmt: skip
    parser.add_argument("--report", type=Path, help="also write the table (markdown) here")
    args = parser.parse_args()
    results = []
    for config in CONFIGS[:1] if args.quick else CONFIGS:
        results.append(run(config))
        print(table(results[-1:]).splitlines()[-1], flush=True)
    text = table(results)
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
            f"`python benchmarks/bullet_speed.py`, one run per row, {_cpu()}. Medians per "
            "stage-1 tick; *rest* is the record row, the phase supervisor and the object "
            "feedback. Acceptance (issue 6): force RMS <= 0.1 N, motion < 2 mm and 0.02 rad, "
            "wall <= 0.5 s per simulated s.\n\n"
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
