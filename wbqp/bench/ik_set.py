"""The ``ik`` benchmark set: Alex's 39-joint fingertip IK with levels that conflict.

Two parts, both on :mod:`.ik_problem` (targets a pure function of the tick):

* **Captured levels** (:func:`capture_ik_set`): the HQP controller runs the problem and the
  stack's levels are stored at every tick, with the configuration and the targets; every
  solver of :mod:`.solvers` then solves the same levels (gaps against DAQP's native
  hierarchy), and pink (when installed) solves the same state from its own tasks.
* **Closed loop** (:func:`run_ik_loop`): each solver drives the problem for the whole run
  from ``q0``: tick time (the whole tick: kinematics, rows and solve; for pink its
  ``solve_ik`` call with its kinematics), held and retried ticks, the linearised residual of
  level 1 and the worst joint-limit violation, and a hash of the final configuration.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import WbqpError
from ..model.state import SystemState
from .config import BenchConfig
from .ik_problem import DT_S, LEVEL1_TIPS, LEVEL2_TIPS, POSTURE_GAIN, TIP_GAIN, TIPS
from .ik_problem import build_alex_ik_problem as build_problem
from .metrics import time_stats
from .sets import BenchProblem, TestSet

FloatArray = NDArray[np.float64]
PINK = "pink"
"""Name of the pink peer in the tables."""


@dataclass(frozen=True)
class IkState:
    """What pink needs to solve a captured tick: the configuration and the tip targets."""

    q: FloatArray
    targets: dict[str, FloatArray]


def capture_ik_set(
    ticks: int, warmup: int, progress: Callable[[int], None] | None = None
) -> TestSet:
    """Run the HQP controller on the problem for ``ticks`` ticks; store each tick's levels.

    Args:
        ticks: Ticks to run and capture.
        warmup: Leading ticks left out of the time statistics.
        progress: Called with 1 after each tick.
    """
    problem = build_problem()
    controller: Any = problem.make_controller()
    stack, grasp = problem.stack, problem.grasp
    captured = []
    for tick in range(ticks):
        problem.set_targets(tick)
        state = controller.state
        levels, hard = stack.solver_levels(grasp, state)  # type: ignore[attr-defined]
        targets = dict(zip(TIPS, problem.targets(tick)))
        captured.append(
            BenchProblem(
                tuple(levels),
                tuple(hard),
                tuple(range(len(levels))),
                ik=IkState(np.array(state.q), targets),
            )
        )
        controller.step()
        if progress is not None:
            progress(1)
    first = captured[0]
    rows = ", ".join(f"{lv.name} ({lv.m})" for lv in first.levels)
    return TestSet(
        key="ik",
        title=(
            f"Alex fingertip IK, 39 joints: {ticks} ticks of one run, levels captured "
            "(a level-2 target out of reach 40 % of the time)"
        ),
        level_labels=("level 1", "level 2", "posture"),
        problems=tuple(captured),
        warmup=warmup,
        info={"n": first.n, "ticks": ticks, "warmup": warmup, "levels": rows, "dt": DT_S},
    )


def make_pink() -> Any:
    """The pink peer on the problem (:class:`~.pink_peer.PinkIk`)."""
    from .pink_peer import PinkIk

    problem = build_problem()
    return PinkIk(
        problem.robot.model,  # type: ignore[attr-defined]
        [LEVEL1_TIPS, LEVEL2_TIPS],
        problem.q0,
        TIP_GAIN,
        POSTURE_GAIN,
        DT_S,
    )


def run_ik_loop(name: str, config: BenchConfig, ticks: int) -> dict[str, Any]:
    """Drive the problem for ``ticks`` ticks with one solver; the loop's statistics.

    Args:
        name: A solver of :func:`~.solvers.closed_loop_solver`, or ``"pink"``.
        config: Weights of the weighted QP.
        ticks: Ticks to run.

    Returns:
        ``{"ticks", "tick" (time statistics), "held", "retried", "fallback",
        "level1_residual_max", "joint_limit_violation_max", "q_sha256"}``; ``{"error"}`` when
        the solver cannot be built.
    """
    from .solvers import closed_loop_solver

    problem = build_problem()
    robot: Any = problem.robot
    lower, upper = robot.lower_limits, robot.upper_limits
    times: list[float] = []
    held = retried = fallback = 0
    level1 = 0.0
    worst_limit = 0.0
    if name == PINK:
        pink = make_pink()
        stack, grasp = problem.stack, problem.grasp
        q = problem.q0.copy()
        for tick in range(ticks):
            problem.set_targets(tick)
            targets = dict(zip(TIPS, problem.targets(tick)))
            start = time.perf_counter()
            try:
                v = pink.velocity(q, targets)
            except WbqpError:
                held += 1
                v = np.zeros(robot.nv)
            times.append(time.perf_counter() - start)
            state = SystemState(q, np.zeros((0, 5)), np.zeros(0))
            levels, _ = stack.solver_levels(grasp, state)  # type: ignore[attr-defined]
            level1 = max(level1, levels[0].violation_norm(v))
            q = q + DT_S * v
            worst_limit = max(worst_limit, _limit_violation(q, lower, upper))
    else:
        try:
            _, backend, replacement = closed_loop_solver(name, config)
        except ValueError as exc:
            return {"error": str(exc)}
        controller: Any = problem.make_controller(backend=backend)
        if replacement is not None:
            controller.use_hierarchy_solver(replacement, name)
        for tick in range(ticks):
            problem.set_targets(tick)
            start = time.perf_counter()
            command = controller.step()
            times.append(time.perf_counter() - start)
            status = command.diagnostics.status
            held += status.startswith("held")
            retried += status == "solved_after_retry"
            fallback += status == "solved_by_fallback"
            level1 = max(level1, float(command.diagnostics.level_violations[0]))
            worst_limit = max(worst_limit, _limit_violation(command.q, lower, upper))
        q = controller.state.q
    stats = time_stats(times)
    return {
        "ticks": ticks,
        "tick": stats,
        "p99_over_median": stats["p99_us"] / stats["median_us"],
        "held": held,
        "retried": retried,
        "fallback": fallback,
        "level1_residual_max": level1,
        "joint_limit_violation_max": worst_limit,
        "q_sha256": hashlib.sha256(np.ascontiguousarray(q).tobytes()).hexdigest()[:16],
    }


def _limit_violation(q: FloatArray, lower: FloatArray, upper: FloatArray) -> float:
    """Largest excursion of ``q`` outside ``[lower, upper]`` (rad), 0 inside."""
    excess = max(float(np.max(lower - q)), float(np.max(q - upper)), 0.0)
    return excess if math.isfinite(excess) else math.inf
