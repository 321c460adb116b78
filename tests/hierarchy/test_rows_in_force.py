"""Rows in force of a cascade run: pushed bounds, fixed level bounds and reused views."""

import numpy as np

from wbqp.hierarchy import HierarchySolver, Level
from wbqp.hierarchy.cascade import _Run
from wbqp.hierarchy.random_problems import HierarchyStream

N = 5


def run_for(solver, rows):
    """A run whose buffers hold ``rows`` inequality rows (one hard block of them)."""
    hard = Level.inequality(np.ones((rows, N)), lower=np.full(rows, -1.0))
    return _Run(solver, [], hard)


def test_pushed_bounds_are_the_widening_formula_bit_for_bit():
    """``bound +- tol (1 + |bound|)`` (and the check bounds), infinite sides kept infinite."""
    rng = np.random.default_rng(0)
    solver = HierarchySolver()
    m = 40
    bounds = np.sort(rng.standard_normal((2, m)) * 10.0 ** rng.integers(-3, 4, m), axis=0)
    bounds[0, rng.random(m) < 0.3] = -np.inf
    bounds[1, rng.random(m) < 0.3] = np.inf
    bounds[:, :3] = [[0.0, -0.0, 1e308], [-0.0, 0.0, 1e308]]
    bounds[0, 3] = -np.inf  # a free row: dropped
    bounds[1, 3] = np.inf
    keep = np.isfinite(bounds[0]) | np.isfinite(bounds[1])
    run = run_for(solver, m)
    run._push(rng.standard_normal((m, N)), bounds)
    kept = bounds[:, keep]
    scale = np.abs(kept) + 1.0
    k = run.k
    assert k == np.count_nonzero(keep)
    np.testing.assert_array_equal(run.LU[:k].T, np.add(kept, scale * solver._fix_steps))
    np.testing.assert_array_equal(run.chk[:, :k], np.add(kept, scale * solver._check_steps))


def test_a_level_met_at_its_start_fixes_the_bounds_of_the_optimum_formula():
    """Met at ``x0`` (some rows on a bound, signed zeros): its own bounds are pushed, which
    is what ``min(l, A x0)``, ``max(u, A x0)`` gives."""
    rng = np.random.default_rng(1)
    solver = HierarchySolver()
    A = rng.standard_normal((6, N))
    x0 = rng.standard_normal(N)
    ax0 = A @ x0
    lower = np.array([ax0[0], -np.inf, ax0[2] - 1.0, -0.0, ax0[4] - 1e-12, -np.inf])
    upper = np.array([np.inf, ax0[1], ax0[2] + 1.0, np.inf, ax0[4], ax0[5] + 2.0])
    A[3] = 0.0  # A x0 = 0 on a -0.0 lower bound
    ax0 = A @ x0
    level = Level(A, lower, upper)
    run = run_for(solver, 6)
    x, _ = run._inequality_level(0, level, x0, np.eye(N))
    assert x is x0 and run.k == 6
    formula = run_for(solver, 6)
    formula._push(A, np.array((np.minimum(lower, ax0), np.maximum(upper, ax0))))
    np.testing.assert_array_equal(run.LU[:6], formula.LU[:6])
    np.testing.assert_array_equal(run.chk[:, :6], formula.chk[:, :6])


def test_views_of_the_rows_in_force_are_made_once_per_size():
    solver = HierarchySolver()
    run = run_for(solver, 8)
    views = run._buffers.in_force(5)
    assert run._buffers.in_force(5) is views
    assert run_for(solver, 8)._buffers is run._buffers  # the next run of the same sizes
    assert run_for(solver, 9)._buffers is not run._buffers
    np.testing.assert_array_equal(views.C, run.C[:5])
    assert views.C.base is run.C and views.lower.base is run.chk
    np.testing.assert_array_equal(views.upper, run.chk[1, :5])


def test_reused_buffers_and_views_change_no_solution():
    """One solver over streams of other structures (other row counts in force) and back."""
    solver = HierarchySolver()
    streams = [HierarchyStream(12, seed=s) for s in (0, 1, 0)]
    for tick, stream in enumerate(streams * 3):
        problem = stream.problem(tick)
        got = solver.solve(problem.levels, problem.constraints)
        fresh = HierarchySolver().solve(problem.levels, problem.constraints)
        np.testing.assert_allclose(got.x, fresh.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.violations, fresh.violations, rtol=0, atol=1e-9)
