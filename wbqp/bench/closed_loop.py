"""Closed-loop runs of the scenario on the ideal plant, and where a stage-1 tick goes.

Each run is ``wbqp.simulate`` of the scenario with ``KinematicPlant``; the solvers that the
controller cannot build by name (cold ProxSuite, DAQP's native hierarchy, the weighted QP)
take the place of its hierarchy solver (same ``solve(levels, constraints)`` interface).

Tick split (HQP): ``stack.solver_levels`` (kinematics, task and constraint rows, levels)
and the hierarchy solve are timed inside ``Controller.step``; the rest (diagnostics,
integration, bookkeeping) is the tick time minus both. ``benchmarks/tick_profile.py`` has
a finer split and cProfile.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import WbqpError
from .config import BenchConfig
from .metrics import time_stats
from .solvers import closed_loop_solver

NEGATIVE_MARGIN = -1e-9
"""A margin below this counts as a violated constraint."""


class TickSplit:
    """Per-tick time of ``stack.solver_levels`` and of the hierarchy solve (wrapped calls)."""

    def __init__(self, controller: Any) -> None:
        self.stack_s: list[float] = []
        self.solve_s: list[float] = []
        self._stack = 0.0
        self._solve = 0.0
        stack = controller.stack
        build = stack.solver_levels
        solver = controller.hierarchy_solver
        solve = solver.solve

        def timed_build(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return build(*args, **kwargs)
            finally:
                self._stack += time.perf_counter() - start

        def timed_solve(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return solve(*args, **kwargs)
            finally:
                self._solve += time.perf_counter() - start

        stack.solver_levels = timed_build
        solver.solve = timed_solve

    def mark(self, _row: dict[str, Any]) -> None:
        """End of a tick (``simulate``'s ``on_record``): store and reset the accumulators."""
        self.stack_s.append(self._stack)
        self.solve_s.append(self._solve)
        self._stack = self._solve = 0.0

    def summary(self, tick_s: np.ndarray) -> dict[str, Any]:
        """Median of each part (us) and its share of the total time."""
        stack, solve = np.array(self.stack_s), np.array(self.solve_s)
        rest = tick_s - stack - solve
        total = float(tick_s.sum())
        parts = {"kinematics+rows": stack, "hierarchy solve": solve, "rest": rest}
        return {
            name: {"median_us": float(np.median(v) * 1e6), "share": float(v.sum() / total)}
            for name, v in parts.items()
        } | {"tick": {"median_us": float(np.median(tick_s) * 1e6), "share": 1.0}}


def run_closed_loop(
    name: str, config: BenchConfig, progress: bool = False, split: bool = False
) -> dict[str, Any]:
    """Run the scenario in closed loop with solver ``name`` and measure it.

    Args:
        name: A solver name (:func:`wbqp.bench.solvers.closed_loop_solver`).
        config: Duration and scenario.
        progress: Show ``simulate``'s progress bar.
        split: Also measure the tick split (hierarchy solvers only).

    Returns:
        Task errors, constraint margins (negative: violated), the largest jump of the
        commanded joint velocity between ticks, the stage-1 tick time statistics and, with
        ``split``, the tick split.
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
    splitter = TickSplit(controller) if split and solver == "hqp" else None
    on_record: Callable[[dict[str, Any]], None] | None = splitter.mark if splitter else None
    duration = scenario.duration if config.duration_s is None else config.duration_s
    try:
        record = simulate(
            scenario,
            controller,
            KinematicPlant(scenario),
            duration,
            progress=progress,
            on_record=on_record,
        )
    except WbqpError as exc:
        return {"completed": False, "error": f"{type(exc).__name__}: {exc}"}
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
    return out
