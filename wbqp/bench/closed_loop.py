"""Closed-loop runs of the scenario on the ideal plant, and where a stage-1 tick goes.

Each run is ``wbqp.simulate`` of the scenario with ``KinematicPlant``; the solvers that the
controller cannot build by name (cold ProxSuite, DAQP's native hierarchy, the weighted QP)
take the place of its hierarchy solver (same ``solve(levels, constraints)`` interface).

Tick split (:class:`TickSplit`): the rows (HQP: ``stack.solver_levels``, kinematics, task
and constraint rows, levels; the projection law: its main rows, group tasks and constraint
costs) and the solve (the hierarchy solve, or the augmented projection) are timed inside
``Controller.step``; the rest (diagnostics, integration, bookkeeping) is the tick time
minus both. ``benchmarks/tick_profile.py`` has a finer split and cProfile.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import WbqpError
from .config import BenchConfig
from .metrics import time_stats
from .same_tick import SameTickReference
from .solvers import closed_loop_solver

NEGATIVE_MARGIN = -1e-9
"""A margin below this counts as a violated constraint."""


ROW_METHODS = ("projection_inputs", "main_rows", "group_task", "total_cost", "total_cost_gradient")
"""The stack's methods the projection law's tick computes its rows and costs with."""
LAW_METHODS = ("compute", "null_projector", "pinv")
"""The augmented projection's methods (eqs. 14, 21; the supervisor's layers 2-3)."""


class TickSplit:
    """Per-tick time of the rows and of the solve of a controller's ticks (wrapped calls).

    HQP: ``stack.solver_levels`` (kinematics, task and constraint rows, levels) and the
    hierarchy solver's ``solve``. Projection law: the stack's :data:`ROW_METHODS` (the main
    rows, each priority group's task, the constraint cost and its gradient) and the
    augmented projection's :data:`LAW_METHODS`. A call made inside another wrapped call
    counts once, in the part of the outermost.
    """

    def __init__(self, controller: Any) -> None:
        self.stack_s: list[float] = []
        self.solve_s: list[float] = []
        self._totals = [0.0, 0.0]  # kinematics+rows, solve
        self._depth = 0
        stack = controller.stack
        solver = controller.hierarchy_solver
        if solver is not None:
            rows, solve = [(stack, "solver_levels")], [(solver, "solve")]
        else:  # the controller keeps its law private: wrap the object the sequencer uses
            law = controller._projection
            rows = [(stack, name) for name in ROW_METHODS]
            solve = [(law, name) for name in LAW_METHODS]
        for part, targets in enumerate((rows, solve)):
            for owner, name in targets:
                setattr(owner, name, self._timed(getattr(owner, name), part))

    def _timed(self, function: Callable[..., Any], part: int) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._depth:
                return function(*args, **kwargs)
            self._depth += 1
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self._totals[part] += time.perf_counter() - start
                self._depth -= 1

        return timed

    def clear(self) -> None:
        """Forget what was timed since the last tick (calls made outside a tick)."""
        self._totals = [0.0, 0.0]

    def mark(self, _row: dict[str, Any] | None = None) -> None:
        """End of a tick (``simulate``'s ``on_record``): store and reset the accumulators."""
        self.stack_s.append(self._totals[0])
        self.solve_s.append(self._totals[1])
        self.clear()

    def summary(self, tick_s: np.ndarray) -> dict[str, Any]:
        """Median of each part (us) and its share of the total time.

        Args:
            tick_s: Time of each marked tick (s), in order.
        """
        stack, solve = np.array(self.stack_s), np.array(self.solve_s)
        rest = tick_s - stack - solve
        total = float(tick_s.sum())
        parts = {"kinematics+rows": stack, "solve": solve, "rest": rest}
        return {
            name: {"median_us": float(np.median(v) * 1e6), "share": float(v.sum() / total)}
            for name, v in parts.items()
        } | {"tick": {"median_us": float(np.median(tick_s) * 1e6), "share": 1.0}}


def run_closed_loop(
    name: str,
    config: BenchConfig,
    progress: bool = False,
    split: bool = False,
    same_tick: bool = False,
) -> dict[str, Any]:
    """Run the scenario in closed loop with solver ``name`` and measure it.

    Args:
        name: A solver name (:func:`wbqp.bench.solvers.closed_loop_solver`).
        config: Duration and scenario.
        progress: Show ``simulate``'s progress bar.
        split: Also measure the tick split (``hqp-proxqp-warm`` and ``projection``: the
            controller's own solver).
        same_tick: Also time DAQP's native hierarchy on every tick's levels, between the
            ticks (:class:`~.same_tick.SameTickReference`; a hierarchy solver only).

    Returns:
        Task errors, constraint margins (negative: violated), the largest jump of the
        commanded joint velocity between ticks, the stage-1 tick time statistics, with
        ``split`` the tick split, with ``same_tick`` the reference's times
        (``same_tick_reference``).
    """
    from ..control import Controller
    from ..plants import KinematicPlant
    from ..scenario import load_scenario
    from ..simulation import simulate
    from ..summary import summarize

    scenario = load_scenario(config.scenario)
    solver, backend, replacement = closed_loop_solver(name, config)
    controller = Controller.from_scenario(scenario, solver=solver, backend=backend)
    if replacement is not None:
        controller.use_hierarchy_solver(replacement, name)
    splitter = TickSplit(controller) if split and replacement is None else None
    on_record: Callable[[dict[str, Any]], None] | None = splitter.mark if splitter else None
    reference = SameTickReference(controller) if same_tick and solver == "hqp" else None
    duration = scenario.duration if config.duration_s is None else config.duration_s
    try:
        record = simulate(
            scenario,
            controller,
            KinematicPlant(scenario),
            duration,
            progress=progress,
            on_tick=reference.solve_kept if reference else None,
            on_record=on_record,
        )
    except WbqpError as exc:
        return {"completed": False, "error": f"{type(exc).__name__}: {exc}"}
    finally:
        if reference is not None:
            reference.solve_kept()  # the last tick's levels
            reference.close()
    limits = scenario["limits"]
    dt = controller.dt
    q_ref = record["q_ref"]
    qdot = np.diff(q_ref, axis=0) / dt
    jump = float(np.abs(np.diff(qdot, axis=0)).max()) if len(qdot) > 1 else 0.0
    pose = record["pose_error"]
    band = record["joint_band_margin"]
    finger = record["finger_distance_min"] - float(limits["finger_safety_distance"])
    clearance = record["link_clearance_min"] - float(limits["link_clearance"])
    margins = np.column_stack([band, finger, np.nan_to_num(clearance, nan=np.inf)])
    summary = summarize(record)
    tick_s = np.asarray(record["tick_time"], dtype=np.float64)
    out: dict[str, Any] = {
        "completed": True,
        "ticks": len(record),
        "pose_error_m": float(np.nanmax(pose[:, :, 0])),
        "pose_error_rad": float(np.nanmax(pose[:, :, 1])),
        "joint_band_margin_rad": float(band.min()),
        "finger_distance_margin_m": float(finger.min()),
        "link_clearance_margin_m": float(np.nanmin(clearance)),
        "violated_ticks": int((margins < NEGATIVE_MARGIN).any(axis=1).sum()),
        "qdot_jump_max_rad_s": jump,
        "eps_f_min": summary.eps_f,
        "eps_m_min": summary.eps_m,
        "solver_events": len(record.meta.get("solver_events", [])),
        "tick": time_stats(tick_s),
    }
    if splitter is not None:
        out["split"] = splitter.summary(tick_s)
    if reference is not None:
        out["same_tick_reference"] = reference.summary()
    return out
