"""Stage-1 tick time of the planar exchange with its full task stack, split by phase.

Usage: PYTHONPATH=. python benchmarks/tick_profile.py [--ticks N] [--profile] [--only hqp-euler]
       [--dump FILE.npz] [--compare FILE.npz]

For every solver/integrator (hqp and projection, Euler and RK4) it builds the case-study
stack (object pose, force and moment residuals, manipulability of the four fingers, palm
distances, posture; joint limits, finger distance, object clearance, contact domain), resets
the controller at the case-study start and runs N ticks (after a few warm-up ticks). Each
tick's wall time (``Controller.step``) is split into

- stack: building the task and constraint rows and the hierarchy's levels (every ``TaskStack``
  method: ``build_levels``/``solver_levels``, ``main_rows``, ``group_task``, ``total_cost``,
  ``total_cost_gradient``, outermost calls),
- solve: the redundancy resolution itself (``Solution.solve_time`` of the QP hierarchy;
  ``AugmentedProjection.compute/pinv/null_projector`` for the projection law),
- other: the rest (controller, sequencer bookkeeping, integration, diagnostics).

``--profile`` prints the cProfile top-25 (cumulative and own time) of each configuration.
``--dump`` writes the reference trajectories (q and eta per tick) and ``--compare`` checks
them against a previous dump (max abs difference), to see that an optimisation keeps results.
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import io
import pstats
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from wbqp.control import Controller
from wbqp.control.build import build_stack
from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.model.robot import Robot
from wbqp.scenario import load_scenario

CONFIGS = (("hqp", "euler"), ("hqp", "rk4"), ("projection", "euler"), ("projection", "rk4"))
FORCES = [2.0, 2.0, 0.05, 0.05]
STACK_METHODS = (
    "build_levels",
    "solver_levels",
    "main_rows",
    "group_task",
    "total_cost",
    "total_cost_gradient",
    "projection_inputs",
)
PROJECTION_METHODS = ("compute", "pinv", "null_projector")


def case_controller(robot: Robot, solver: str, integrator: str) -> Controller:
    q0 = case_start_configuration()
    grasp = case_grasp(robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    stack = build_stack(load_scenario("object_exchange"), robot)
    ctrl = Controller(grasp, stack, solver=solver, integrator=integrator)
    ctrl.reset(q0, forces=FORCES)
    return ctrl


CLOCK: Callable[[], float] = time.perf_counter


class Timer:
    """Accumulates the time of the outermost calls of wrapped methods."""

    def __init__(self) -> None:
        self.total = 0.0
        self._depth = 0

    def wrap(self, owner: Any, name: str) -> None:
        method = getattr(owner, name, None)
        if method is None:  # an older version of the package
            return

        @functools.wraps(method)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._depth:
                return method(*args, **kwargs)
            self._depth += 1
            start = CLOCK()
            try:
                return method(*args, **kwargs)
            finally:
                self.total += CLOCK() - start
                self._depth -= 1

        setattr(owner, name, timed)


def instrument(ctrl: Controller) -> tuple[Timer, Timer, Callable[[], float]]:
    """Timers of the stack building and of the solve (returns a reader of the QP time)."""
    stack_timer, solve_timer = Timer(), Timer()
    for name in STACK_METHODS:
        stack_timer.wrap(ctrl.stack, name)
    qp_time = [0.0]
    hqp = ctrl._hqp
    if hqp is not None:
        solve = hqp.solve

        def timed_solve(*args: Any, **kwargs: Any) -> Any:
            start = CLOCK()
            solution = solve(*args, **kwargs)
            # the solver's own solve_time (wall), or the same call on the CPU clock
            qp_time[0] += solution.solve_time if CLOCK is time.perf_counter else CLOCK() - start
            return solution

        hqp.solve = timed_solve  # type: ignore[method-assign]
    else:
        for name in PROJECTION_METHODS:
            solve_timer.wrap(ctrl._projection, name)

    def solve_total() -> float:
        return qp_time[0] + solve_timer.total

    return stack_timer, solve_timer, solve_total


def run(robot: Robot, solver: str, integrator: str, ticks: int, warmup: int) -> dict[str, Any]:
    ctrl = case_controller(robot, solver, integrator)
    stack_timer, _, solve_total = instrument(ctrl)
    rows = []
    qs, etas = [], []
    for k in range(warmup + ticks):
        s0, v0 = stack_timer.total, solve_total()
        start = CLOCK()
        command = ctrl.step()
        elapsed = CLOCK() - start
        qs.append(command.q)
        etas.append(command.state.eta.copy())
        if k >= warmup:
            stack = stack_timer.total - s0
            solve = solve_total() - v0
            rows.append((elapsed, stack, solve, elapsed - stack - solve))
    return {"times": np.array(rows), "q": np.array(qs), "eta": np.array(etas)}


def profile(robot: Robot, solver: str, integrator: str, ticks: int) -> str:
    ctrl = case_controller(robot, solver, integrator)
    for _ in range(5):
        ctrl.step()
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(ticks):
        ctrl.step()
    profiler.disable()
    out = io.StringIO()
    stats = pstats.Stats(profiler, stream=out)
    stats.sort_stats("cumulative").print_stats(25)
    stats.sort_stats("tottime").print_stats(25)
    return out.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=200, help="timed ticks per configuration")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--only", default=None, help="e.g. hqp-euler, projection-rk4")
    parser.add_argument("--profile", action="store_true", help="print a cProfile top-25")
    parser.add_argument("--dump", default=None, help="write the trajectories to this .npz")
    parser.add_argument("--compare", default=None, help="compare with a previous --dump")
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall (perf_counter) or cpu (thread CPU time: steadier on a loaded machine)",
    )
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.perf_counter if args.clock == "wall" else time.thread_time

    robot = Robot.load("planar_bimanual")
    configs = [c for c in CONFIGS if args.only is None or "-".join(c) == args.only]
    dumps: dict[str, np.ndarray] = {}
    reference = dict(np.load(args.compare)) if args.compare else {}
    print(f"{args.ticks} ticks per configuration ({args.clock} ms per tick: median / p95)")
    header = f"{'config':<18}{'total':>16}{'stack':>16}{'solve':>16}{'other':>16}"
    print(header)
    for solver, integrator in configs:
        label = f"{solver}-{integrator}"
        result = run(robot, solver, integrator, args.ticks, args.warmup)
        t = result["times"] * 1e3
        cells = [f"{np.median(t[:, j]):7.3f} /{np.percentile(t[:, j], 95):7.3f}" for j in range(4)]
        print(f"{label:<18}" + "".join(f"{c:>16}" for c in cells))
        dumps[f"{label}.q"], dumps[f"{label}.eta"] = result["q"], result["eta"]
        if reference:
            for key in (f"{label}.q", f"{label}.eta"):
                if key in reference:
                    n = min(len(reference[key]), len(dumps[key]))
                    diff = np.nanmax(np.abs(reference[key][:n] - dumps[key][:n]))
                    print(f"    {key}: max |difference| to reference = {diff:.3e}")
    if args.dump:
        np.savez(args.dump, **dumps)
    if args.profile:
        for solver, integrator in configs:
            print(f"\n===== cProfile {solver}-{integrator} ({args.ticks} ticks) =====")
            print(profile(robot, solver, integrator, args.ticks))


if __name__ == "__main__":
    main()
