"""The ``ik`` benchmark set: Alex's 39-joint fingertip IK with levels that conflict.

Two parts, both on :mod:`.ik_problem` (targets a pure function of the tick):

* **Captured levels** (:func:`capture_ik_set`): the HQP controller runs the problem and the
  stack's levels are stored at every tick, with the configuration and the targets; every
  solver of :mod:`.solvers` then solves the same levels (gaps against DAQP's native
  hierarchy), and pink (when installed) solves the same state from its own tasks.
* **Closed loop** (:func:`run_ik_loops`): every solver drives the problem for the whole run
  from ``q0``, the solvers interleaved tick by tick: tick time (the whole tick: kinematics,
  rows and solve; for pink its ``solve_ik`` call with its kinematics), held and retried
  ticks, the linearised residual of level 1 and the worst joint-limit violation, and a hash
  of the final configuration.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Sequence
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
from .same_tick import SameTickReference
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


class _IkLoop:
    """One solver driving the problem from ``q0``, a tick at a time (its own problem copy).

    Args:
        name: A solver of :func:`~.solvers.closed_loop_solver`, or ``"pink"``.
        config: Weights of the weighted QP.
        same_tick: Time DAQP's native hierarchy on each tick's levels after the tick
            (:class:`~.same_tick.SameTickReference`; the controller's own hierarchy only).

    Raises:
        ValueError: for a solver :func:`~.solvers.closed_loop_solver` cannot build.
    """

    def __init__(self, name: str, config: BenchConfig, same_tick: bool = False) -> None:
        from .solvers import closed_loop_solver

        self.problem = problem = build_problem()
        robot: Any = problem.robot
        self.lower, self.upper = robot.lower_limits, robot.upper_limits
        self.nv = robot.nv
        self.times: list[float] = []
        self.held = self.retried = self.fallback = 0
        self.level1 = 0.0
        self.worst_limit = 0.0
        self.pink: Any = None
        self.controller: Any = None
        self.reference: SameTickReference | None = None
        self.q = problem.q0.copy()  # the configuration after the last tick
        if name == PINK:
            self.pink = make_pink()
        else:
            _, backend, replacement = closed_loop_solver(name, config)
            self.controller = problem.make_controller(backend=backend)
            if replacement is not None:
                self.controller.use_hierarchy_solver(replacement, name)
            elif same_tick:
                self.reference = SameTickReference(self.controller)

    def tick(self, tick: int) -> None:
        """Targets of ``tick``, one timed step, the statistics of its command."""
        problem = self.problem
        problem.set_targets(tick)
        if self.pink is None:
            start = time.perf_counter()
            command = self.controller.step()
            self.times.append(time.perf_counter() - start)
            status = command.diagnostics.status
            self.held += status.startswith("held")
            self.retried += status == "solved_after_retry"
            self.fallback += status == "solved_by_fallback"
            self.level1 = max(self.level1, float(command.diagnostics.level_violations[0]))
            self.q = command.q
            if self.reference is not None:
                self.reference.solve_kept()
        else:
            targets = dict(zip(TIPS, problem.targets(tick)))
            start = time.perf_counter()
            try:
                v = self.pink.velocity(self.q, targets)
            except WbqpError:
                self.held += 1
                v = np.zeros(self.nv)
            self.times.append(time.perf_counter() - start)
            state = SystemState(self.q, np.zeros((0, 5)), np.zeros(0))
            levels, _ = problem.stack.solver_levels(problem.grasp, state)  # type: ignore[attr-defined]
            self.level1 = max(self.level1, levels[0].violation_norm(v))
            self.q = self.q + DT_S * v
        self.worst_limit = max(self.worst_limit, _limit_violation(self.q, self.lower, self.upper))

    def result(self) -> dict[str, Any]:
        """The loop's statistics (see :func:`run_ik_loops`)."""
        q = self.q
        stats = time_stats(self.times)
        extra = {}
        if self.reference is not None:
            self.reference.close()
            extra = {"same_tick_reference": self.reference.summary()}
        return {
            **extra,
            "ticks": len(self.times),
            "tick": stats,
            "p99_over_median": stats["p99_us"] / stats["median_us"],
            "held": self.held,
            "retried": self.retried,
            "fallback": self.fallback,
            "level1_residual_max": self.level1,
            "joint_limit_violation_max": self.worst_limit,
            "q_sha256": hashlib.sha256(np.ascontiguousarray(q).tobytes()).hexdigest()[:16],
        }


def run_ik_loops(
    names: Sequence[str],
    config: BenchConfig,
    ticks: int,
    progress: Callable[[int], None] | None = None,
    same_tick: Sequence[str] = (),
) -> dict[str, dict[str, Any]]:
    """Drive the problem with every solver for ``ticks`` ticks, interleaved tick by tick.

    Each solver follows its own trajectory; at every tick each takes its step in turn (the
    order rotating from tick to tick), so that a change of the machine's load falls on all
    of them alike and their tick times compare within the run.

    Args:
        names: Solvers of :func:`~.solvers.closed_loop_solver`, or ``"pink"``.
        config: Weights of the weighted QP.
        ticks: Ticks to run.
        progress: Called with 1 after each tick (of every solver).
        same_tick: Solvers whose every tick's levels DAQP's native hierarchy also solves,
            after the tick (``same_tick_reference`` in their result).

    Returns:
        Per solver ``{"ticks", "tick" (time statistics), "p99_over_median", "held",
        "retried", "fallback", "level1_residual_max", "joint_limit_violation_max",
        "q_sha256"}``, or ``{"error"}`` when it cannot be built or a tick raised (its loop
        ends there, the others go on).

    Raises:
        ValueError: if a solver is named twice.
    """
    if len(set(names)) != len(names):
        raise ValueError(f"each solver once, got {list(names)}")
    results: dict[str, dict[str, Any]] = {}
    loops: list[tuple[str, _IkLoop]] = []
    for name in names:
        try:
            loops.append((name, _IkLoop(name, config, name in same_tick)))
        except ValueError as exc:
            results[name] = {"error": str(exc)}
    for tick in range(ticks):
        turn = tick % len(loops) if loops else 0
        for name, loop in loops[turn:] + loops[:turn]:
            try:
                loop.tick(tick)
            except Exception as exc:  # one solver's failure ends its loop only
                results[name] = {"error": f"{type(exc).__name__} at tick {tick}: {exc}"}
        loops = [(name, loop) for name, loop in loops if name not in results]
        if progress is not None:
            progress(1)
    results.update({name: loop.result() for name, loop in loops})
    return {name: results[name] for name in names}


def _limit_violation(q: FloatArray, lower: FloatArray, upper: FloatArray) -> float:
    """Largest excursion of ``q`` outside ``[lower, upper]`` (rad), 0 inside."""
    excess = max(float(np.max(lower - q)), float(np.max(q - upper)), 0.0)
    return excess if math.isfinite(excess) else math.inf
