"""Compare the hierarchy's QP backends on your own levels (plain matrices, no robot).

A strict hierarchy over 12 variables ``x`` (seeded random rows):

1. three equalities ``A1 x = b1`` (reachable: met exactly);
2. four one-sided rows ``A2 x >= lo2`` (an inequality task, e.g. keep a margin);
3. eight equalities ``A3 x = b3`` that conflict with the levels above (met in least squares);

with hard bounds ``-1 <= x <= 1`` at every level. Every installed backend
(``wbqp.hierarchy.available_backends()``) solves the same problem; the strict optimum is
unique (each level's violation ``||v_k||`` is the least possible given the levels above,
and the final ``min |x|^2`` step makes ``x`` unique), so the backends must agree with each
other, level by level.

Run: python examples/hierarchy_backends.py
"""

from __future__ import annotations

import numpy as np

from wbqp.hierarchy import HierarchySolver, Level, available_backends


def make_levels(n: int = 12, seed: int = 0) -> tuple[list[Level], Level]:
    """The three levels and the hard bounds."""
    rng = np.random.default_rng(seed)
    A1, A2, A3 = (rng.standard_normal((m, n)) for m in (3, 4, 8))
    b1 = 0.3 * rng.standard_normal(3)
    lo2 = rng.uniform(0.2, 0.5, 4)
    b3 = 2.0 * rng.standard_normal(8)  # too far for the bounds: a least-squares level
    levels = [
        Level(A1, b1, b1, name="equalities"),
        Level(A2, lo2, np.full(4, np.inf), name="margins"),
        Level(A3, b3, b3, name="conflicting"),
    ]
    bounds = Level(np.eye(n), -np.ones(n), np.ones(n), name="bounds")
    return levels, bounds


def main() -> dict[str, float]:
    """Solve with every backend; return each one's largest deviation (x) from the first."""
    levels, bounds = make_levels()
    # The default solver first tries each level in closed form on a guessed active set (KKT
    # checked); active_set=False sends every constrained level to the backend's QP instead.
    solvers = {"closed-form": HierarchySolver("proxqp", fallback=None)}
    for name in available_backends():
        solvers[name] = HierarchySolver(name, fallback=None, active_set=False)
    print(f"backends installed: {', '.join(available_backends())}")
    print(f"{'solver':<12} {'level violations ||v_k||':<42} {'hard':>8} {'QPs':>4}")
    solutions = {}
    for name, solver in solvers.items():
        solution = solver.solve(levels, bounds)
        solutions[name] = solution
        violations = "  ".join(f"{v:.6e}" for v in solution.violations)
        print(
            f"{name:<12} {violations:<42} {solution.constraint_violation:8.1e} "
            f"{solution.qp_solves:4d}"
        )
    reference = solutions["closed-form"]
    print("\nagainst the closed-form solve:")
    deviations = {}
    for name, solution in solutions.items():
        deviations[name] = float(np.abs(solution.x - reference.x).max())
        worse = solution.violations - reference.violations  # > 0: a level less well met
        print(
            f"  {name:<12} max |x - x_ref| = {deviations[name]:.1e}, "
            f"violation differences per level {np.array2string(worse, precision=1)}"
        )
    return deviations


if __name__ == "__main__":
    main()
