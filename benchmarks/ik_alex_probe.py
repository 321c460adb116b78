"""Probe: the HQP controller on the 39-joint Alex fingertip IK with conflicting levels.

Usage: PYTHONPATH=. python benchmarks/ik_alex_probe.py [--ticks N] [--reference]
       [--json OUT.json] [--q OUT.npy] [--backend proxqp] [--clock wall|cpu] [--quiet]

The problem is :func:`wbqp.bench.ik_problem.build_alex_ik_problem` (3 levels: 4 index/thumb
tips, 6 other tips, posture; joint limits; one level-1 target pushed out of reach during
part of every period). Each tick: the targets of the tick are set, ``Controller.step`` runs
(``solver="hqp"``, ``on_failure="hold"``), and the probe records the status, the events,
the levels' violations, the tick time and ``q``.

It prints (and writes with ``--json``):

- ticks held / solved after a retry / solved by the fallback, events;
- tick time median, p95, p99, max (ms), p99 / median, and the median of the ticks in which
  level 1 conflicts against the others' (``--clock cpu``: the thread's CPU time; with
  ``--repeat R`` also the same statistics of each tick's fastest of ``R`` runs, which removes
  the noise of a shared machine: every run does the same work, bit for bit);
- the largest joint-limit violation of ``q`` (rad);
- SHA-256 of ``q`` over all ticks (as ``.npy`` bytes: compare two fresh processes);
- with ``--reference``: level 1's violation against the optimum of level 1 alone under the
  hard rows (an independent bounded least squares, ``scipy.optimize.lsq_linear`` with the
  exact active-set method ``bvls``; the hard rows of this stack are a box on ``qdot``), the
  number of ticks in which level 1 conflicts, and level 2's gap to DAQP's native hierarchy
  and to a direct QP (see :func:`_reference_check`).
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import time
from collections import Counter
from typing import Any

import numpy as np

from wbqp.bench.ik_problem import TICKS, build_alex_ik_problem


def npy_bytes(array: np.ndarray) -> bytes:
    """``array`` as the bytes of a ``.npy`` file."""
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def tick_stats(tick_s: np.ndarray, conflict: np.ndarray) -> dict[str, float]:
    """Median, p95, p99, max (ms), their ratios to the median, and the conflict ticks' median."""
    med = float(np.median(tick_s))
    p99 = float(np.percentile(tick_s, 99))
    calm = tick_s[~conflict] if np.count_nonzero(~conflict) else tick_s
    stormy = tick_s[conflict] if np.count_nonzero(conflict) else tick_s
    return {
        "median": med * 1e3,
        "p95": float(np.percentile(tick_s, 95)) * 1e3,
        "p99": p99 * 1e3,
        "max": float(tick_s.max()) * 1e3,
        "p99_over_median": p99 / med,
        "max_over_median": float(tick_s.max()) / med,
        "median_conflict": float(np.median(stormy)) * 1e3,
        "median_no_conflict": float(np.median(calm)) * 1e3,
        "conflict_over_no_conflict": float(np.median(stormy) / np.median(calm)),
    }


def run_probe(
    ticks: int = TICKS,
    backend: str = "proxqp",
    reference: bool = False,
    capture: bool = False,
    clock: str = "wall",
) -> dict[str, Any]:
    """Run the probe; returns the per-tick arrays and the summary (see the module doc)."""
    now = time.perf_counter if clock == "wall" else time.thread_time
    problem = build_alex_ik_problem()
    controller = problem.make_controller(backend=backend)
    solver = controller.hierarchy_solver
    captured: list[tuple[list[Any], list[Any], Any]] = []
    if reference or capture:
        solve = solver.solve

        def capturing(levels: Any, constraints: Any = None) -> Any:
            solution = solve(levels, constraints)
            captured.append((list(levels), list(constraints or []), solution))
            return solution

        solver.solve = capturing
    robot = problem.robot
    lower, upper = robot.lower_limits, robot.upper_limits  # type: ignore[attr-defined]
    qs = np.empty((ticks, robot.nq))  # type: ignore[attr-defined]
    tick_s = np.empty(ticks)
    statuses: list[str] = []
    events: list[str] = []
    violations = []
    limit_violation = 0.0
    for k in range(ticks):
        problem.set_targets(k)
        start = now()
        command = controller.step()
        tick_s[k] = now() - start
        d = command.diagnostics
        statuses.append(d.status)
        events.extend(f"tick {k}: {e}" for e in d.events)
        violations.append(np.asarray(d.level_violations, dtype=float))
        qs[k] = command.q
        excess = max(float((lower - command.q).max()), float((command.q - upper).max()), 0.0)
        limit_violation = max(limit_violation, excess)
    counts = Counter("held" if s.startswith("held") else s for s in statuses)
    level1 = np.array([v[0] if v.size else np.nan for v in violations])
    conflict = level1 > 1e-9  # level 1 cannot be met (it conflicts with itself or the limits)
    summary: dict[str, Any] = {
        "ticks": ticks,
        "backend": backend,
        "clock": clock,
        "statuses": dict(counts),
        "held": counts.get("held", 0),
        "retried": counts.get("solved_after_retry", 0),
        "fallback": counts.get("solved_by_fallback", 0),
        "events": len(events),
        "level1_conflict_ticks": int(np.count_nonzero(conflict)),
        "tick_ms": tick_stats(tick_s, conflict),
        "joint_limit_violation_rad": limit_violation,
        "q_sha256": hashlib.sha256(npy_bytes(qs)).hexdigest(),
        "first_events": events[:20],
    }
    if reference:
        summary["reference"] = _reference_check(captured)
    return {
        "summary": summary,
        "q": qs,
        "tick_s": tick_s,
        "statuses": statuses,
        "violations": violations,
        "captured": captured,
    }


def _reference_check(captured: list[tuple[list[Any], list[Any], Any]]) -> dict[str, Any]:
    """Level 1 against its own optimum; level 2 against DAQP's native hierarchy and a QP.

    Level 1 alone under the hard rows (a box on ``qdot`` in this stack) is a bounded least
    squares, solved by ``scipy.optimize.lsq_linear`` with the exact active-set method
    ``bvls``. Level 2: DAQP's native hierarchy (exact through residual variables, to its
    tolerance; where it ends above our level-1 optimum, its level 2 is not comparable), and
    a direct QP (clarabel, tight tolerances) of level 2 with level 1 held at its optimal
    values ``A_1 x`` (unique) under the box.
    """
    import qpsolvers
    from scipy import sparse
    from scipy.optimize import lsq_linear

    from wbqp.bench.reference import DaqpNativeHierarchy

    daqp = DaqpNativeHierarchy()
    worst_gap1 = 0.0
    worst_feasible1 = 0.0
    worst_gap2_daqp = 0.0
    worst_gap2_qp = 0.0
    conflicts = 0
    daqp_level1_above = 0
    qp_checked = 0  # ticks where the QP reached its tolerance (a set without interior may not)
    for levels, hard, solution in captured:
        level1, level2 = levels[0], levels[1]
        (box,) = hard
        nv = box.m
        lo = np.array(box.lower)
        up = np.array(box.upper)
        fit = lsq_linear(level1.A[:, :nv], level1.lower, bounds=(lo, up), method="bvls", tol=1e-14)
        x_ref = np.zeros(level1.n)
        x_ref[:nv] = np.clip(fit.x, lo, up)
        best1 = level1.violation_norm(x_ref)
        ours1 = float(solution.violations[0])
        if best1 > 1e-9:
            conflicts += 1
            worst_gap1 = max(worst_gap1, ours1 - best1)
        else:
            worst_feasible1 = max(worst_feasible1, ours1)
        ref = daqp.solve(levels, hard)
        if float(ref.violations[0]) > ours1 + 1e-9 * (1.0 + ours1):
            daqp_level1_above += 1
        else:
            worst_gap2_daqp = max(
                worst_gap2_daqp, float(solution.violations[1] - ref.violations[1])
            )
        A1, A2 = level1.A[:, :nv], level2.A[:, :nv]
        x2 = qpsolvers.solve_qp(
            sparse.csc_matrix(A2.T @ A2 + 1e-12 * np.eye(nv)),
            -A2.T @ level2.lower,
            A=sparse.csc_matrix(A1),
            b=A1 @ solution.x[:nv],
            lb=lo,
            ub=up,
            solver="clarabel",
            tol_gap_abs=1e-12,
            tol_gap_rel=1e-12,
            tol_feas=1e-12,
        )
        if x2 is not None:
            qp_checked += 1
            best2 = float(np.linalg.norm(A2 @ x2 - level2.lower))
            worst_gap2_qp = max(worst_gap2_qp, float(solution.violations[1]) - best2)
    return {
        "level1_conflict_ticks": conflicts,
        "level1_residual_when_feasible_max": worst_feasible1,
        "level1_gap_to_optimum_when_conflicting_max": worst_gap1,
        "level2_gap_to_daqp_native_max": worst_gap2_daqp,
        "daqp_native_level1_above_ours_ticks": daqp_level1_above,
        "level2_gap_to_qp_with_level1_fixed_max": worst_gap2_qp,
        "level2_qp_checked_ticks": qp_checked,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=TICKS)
    parser.add_argument("--backend", default="proxqp")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="run R times in this process; also report each tick's fastest run (the work per "
        "tick is the same in every run: this removes the noise of a shared machine)",
    )
    parser.add_argument("--reference", action="store_true", help="check level optima")
    parser.add_argument("--json", help="write the summary here")
    parser.add_argument("--q", help="write q (ticks, nq) here as .npy")
    parser.add_argument("--quiet", action="store_true", help="print only the summary JSON")
    args = parser.parse_args()
    result = run_probe(args.ticks, args.backend, args.reference, clock=args.clock)
    summary = result["summary"]
    if args.repeat > 1:
        times = [result["tick_s"]]
        hashes = {summary["q_sha256"]}
        for _ in range(args.repeat - 1):
            again = run_probe(args.ticks, args.backend, clock=args.clock)
            times.append(again["tick_s"])
            hashes.add(again["summary"]["q_sha256"])
        level1 = np.array([v[0] if v.size else np.nan for v in result["violations"]])
        fastest = np.min(np.array(times), axis=0)
        summary["repeat"] = args.repeat
        summary["same_q_in_every_run"] = len(hashes) == 1
        summary["tick_ms_fastest_of_runs"] = tick_stats(fastest, level1 > 1e-9)
        summary["median_ms_per_run"] = [float(np.median(t)) * 1e3 for t in times]
    if args.q:
        with open(args.q, "wb") as handle:
            handle.write(npy_bytes(result["q"]))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(summary, handle, indent=2)
    print(json.dumps(summary, indent=None if args.quiet else 2))


if __name__ == "__main__":
    main()
