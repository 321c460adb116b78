"""The cascade against independent references (exact null-space LexLS, slack-QP cascade)."""

import numpy as np
import pytest
import qpsolvers
import scipy.linalg
import scipy.sparse

from wbqp.errors import (
    InfeasibleConstraints,
    InvalidInput,
    SolverFailure,
    UnknownBackend,
    WbqpError,
)
from wbqp.hierarchy import HierarchySolver, Level, Solution, available_backends, solve
from wbqp.hierarchy.backends import QPResult
from wbqp.hierarchy.random_problems import HierarchyStream

BACKENDS = available_backends()
# osqp (ADMM) cannot reach 1e-6 relative per level reliably; it is compared more loosely.
STRICT_BACKENDS = [b for b in BACKENDS if b != "osqp"]


# ---------------------------------------------------------------- independent references
def lexls_reference(levels, n):
    """Exact lexicographic least squares for equality-only levels (scipy null spaces)."""
    x = np.zeros(n)
    basis = np.eye(n)
    for level in levels:
        if level.m == 0 or basis.shape[1] == 0:
            continue
        M = level.A @ basis
        y = scipy.linalg.lstsq(M, level.lower - level.A @ x, cond=1e-10)[0]
        x = x + basis @ y
        basis = basis @ scipy.linalg.null_space(M, rcond=1e-10)
    x = x - basis @ (basis.T @ x)
    return x, np.array([np.linalg.norm(lv.A @ x - lv.lower) for lv in levels])


def csc(M):
    """clarabel takes CSC matrices (qpsolvers warns when it converts dense ones)."""
    return scipy.sparse.csc_matrix(M)


def slack_cascade_reference(levels, constraints, n, tol=1e-8):
    """Lexicographic cascade in the full space with explicit slacks, solved by clarabel.

    Level k: min |w|^2 over (x, w) s.t. hard rows, l_j <= A_j x - w_j* <= u_j for j < k
    (optimal slacks fixed), and l_k <= A_k x - w <= u_k. Returns x and |w_k*| per level.
    """
    settings = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
    fixed = []  # (A, lower, upper) rows already fixed, in x
    for c in constraints:
        fixed.append((c.A, c.lower, c.upper))
    norms = []
    for level in levels:
        m = level.m
        if m == 0:
            norms.append(0.0)
            continue
        rows, ups = [], []
        for A, lo, up in fixed:
            pad = np.zeros((A.shape[0], m))
            fin_u, fin_l = np.isfinite(up), np.isfinite(lo)
            rows += [np.hstack([A, pad])[fin_u], -np.hstack([A, pad])[fin_l]]
            ups += [up[fin_u] + tol, -lo[fin_l] + tol]
        own = np.hstack([level.A, -np.eye(m)])
        fin_u, fin_l = np.isfinite(level.upper), np.isfinite(level.lower)
        rows += [own[fin_u], -own[fin_l]]
        ups += [level.upper[fin_u], -level.lower[fin_l]]
        P = scipy.linalg.block_diag(np.zeros((n, n)), np.eye(m))
        sol = qpsolvers.solve_problem(
            qpsolvers.Problem(csc(P), np.zeros(n + m), csc(np.vstack(rows)), np.concatenate(ups)),
            solver="clarabel",
            **settings,
        )
        assert sol.found
        w = sol.x[n:]
        norms.append(float(np.linalg.norm(w)))
        fixed.append((level.A, level.lower + w, level.upper + w))
    rows, ups = [], []
    for A, lo, up in fixed:
        fin_u, fin_l = np.isfinite(up), np.isfinite(lo)
        rows += [A[fin_u], -A[fin_l]]
        ups += [up[fin_u] + tol, -lo[fin_l] + tol]
    G = csc(np.vstack(rows)) if rows else None
    h = np.concatenate(ups) if ups else None
    sol = qpsolvers.solve_problem(
        qpsolvers.Problem(csc(np.eye(n)), np.zeros(n), G, h), solver="clarabel", **settings
    )
    assert sol.found
    return sol.x, np.array(norms)


def assert_lexicographic(sol, ref_violations, rtol=1e-6):
    gap = np.abs(sol.violations - ref_violations)
    assert np.all(gap <= rtol * np.maximum(1.0, ref_violations)), (
        f"violations {sol.violations} vs reference {ref_violations} (gap {gap})"
    )


# ---------------------------------------------------------------- random test problems
def random_equality_hierarchy(rng, n):
    """Rank-deficient, conflicting, empty and over-determined equality levels."""

    def rank_k(m, k):
        return rng.standard_normal((m, k)) @ rng.standard_normal((k, n))

    specs = [
        Level.equality(rank_k(3, 3), rng.standard_normal(3), name="full"),
        Level.equality(rank_k(4, 2), rng.standard_normal(4), name="rank-deficient"),
        Level(np.zeros((0, n)), np.zeros(0), np.zeros(0), name="empty"),
        Level.equality(rank_k(3, 3), rng.standard_normal(3), name="conflicting"),
        Level.equality(rng.standard_normal((n + 2, n)), rng.standard_normal(n + 2), name="over"),
        Level.equality(rng.standard_normal((2, n)), rng.standard_normal(2), name="no freedom"),
    ]
    return specs


def random_mixed_hierarchy(rng, n, box=1.0):
    """Equalities, one-sided and two-sided inequalities, a hard box that binds."""
    target = rng.uniform(-2.0, 2.0, n)
    A1 = rng.standard_normal((2, n))
    A2 = rng.standard_normal((3, n))
    A3 = rng.standard_normal((2, n))
    A4 = rng.standard_normal((3, 2)) @ rng.standard_normal((2, n))
    levels = [
        Level.equality(A1, 0.3 * A1 @ target, name="main"),
        Level.inequality(A2, lower=A2 @ target, name="one-sided"),
        Level(A3, A3 @ target - 0.1, A3 @ target + 0.1, name="interval"),
        Level.equality(A4, A4 @ target + rng.standard_normal(3), name="rank-deficient"),
        Level.equality(np.eye(n), rng.uniform(-1.5, 1.5, n), name="posture"),
    ]
    return levels, [Level.box(n, -box, box)]


# ---------------------------------------------------------------- lexicographic optimality
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", range(3))
def test_equality_hierarchy_matches_exact_lexls(backend, seed):
    rng = np.random.default_rng(seed)
    n = 7
    levels = random_equality_hierarchy(rng, n)
    x_ref, v_ref = lexls_reference(levels, n)
    sol = solve(levels, backend=backend)
    assert_lexicographic(sol, v_ref, rtol=1e-6 if backend != "osqp" else 1e-4)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-6 if backend != "osqp" else 1e-3)
    assert sol.met[0] and not sol.met[3]  # the full-rank top level is met, the conflict not
    assert sol.qp_solves == 0  # no inequalities at all: closed-form path only


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", range(4))
def test_mixed_hierarchy_with_box_matches_slack_qp_cascade(backend, seed):
    rng = np.random.default_rng(100 + seed)
    n = 8
    levels, constraints = random_mixed_hierarchy(rng, n)
    _, v_ref = slack_cascade_reference(levels, constraints, n)
    # The default path (closed forms first, the active-set search for equality levels) and the
    # backend's QPs alone (every level through a QP) reach the same optimum.
    # Without the closed-form refinement, DAQP's proximal iterations on the semidefinite
    # level Hessians stop ~1e-6 short (the default path refines them to the optimum).
    qp_only_rtol = {"osqp": 1e-3, "daqp": 1e-5}.get(backend, 1e-6)
    for options in ({}, {"active_set": False}):
        sol = HierarchySolver(backend, **options).solve(levels, constraints)
        rtol = qp_only_rtol if options else (1e-6 if backend != "osqp" else 1e-3)
        assert_lexicographic(sol, v_ref, rtol=rtol)
        assert sol.constraint_violation <= 1e-7
        assert np.all(np.abs(sol.x) <= 1.0 + 1e-7)
        assert np.all(np.isfinite(sol.x))
        assert sol.backend == backend
    assert sol.qp_solves >= 1


def test_mixed_reference_really_exercises_the_box_and_inequalities():
    # Guard against a vacuous comparison: the box binds and lower levels are not met.
    rng = np.random.default_rng(100)
    levels, constraints = random_mixed_hierarchy(rng, 8)
    sol = solve(levels, constraints)
    assert np.sum(np.abs(np.abs(sol.x) - 1.0) < 1e-7) >= 1
    assert not sol.all_met


def test_final_regularisation_picks_the_minimum_norm_solution():
    # One equality on 3 variables: the optimal set is a plane; min |x| is its closest point.
    a = np.array([[1.0, 2.0, 2.0]])
    sol = solve([Level.equality(a, [9.0])])
    np.testing.assert_allclose(sol.x, a[0] * 9.0 / 9.0, atol=1e-12)
    unregularised = solve([Level.equality(a, [9.0])], regularization=0.0)
    assert unregularised.violations[0] < 1e-12


def test_regularisation_under_active_box_matches_reference():
    n = 4
    levels = [Level.equality(np.ones((1, n)), [3.0])]
    box = Level.box(n, [-1.0, -1.0, -1.0, -1.0], [0.5, 2.0, 2.0, 2.0])
    sol = solve(levels, box)
    x_ref, _ = slack_cascade_reference(levels, [box], n)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-6)
    assert sol.x[0] == pytest.approx(0.5, abs=1e-7)


def test_weighted_single_qp_does_not_reach_the_lexicographic_optimum():
    # Level 1: x0 + x1 = 1. Level 2: x0 = 3 and x1 = 3 (conflicts with level 1).
    A1, b1 = np.array([[1.0, 1.0]]), np.array([1.0])
    A2, b2 = np.eye(2), np.array([3.0, 3.0])
    levels = [Level.equality(A1, b1), Level.equality(A2, b2)]
    strict = solve(levels)
    assert strict.violations[0] < 1e-10
    np.testing.assert_allclose(strict.x, [0.5, 0.5], atol=1e-10)
    # Weighted QP with a large weight on level 1 (what a soft-priority controller does).
    weight = 1e3
    P = weight * A1.T @ A1 + A2.T @ A2
    q = -(weight * A1.T @ b1 + A2.T @ b2)
    x_weighted = np.linalg.solve(P, -q)
    weighted_violations = np.array([lv.violation_norm(x_weighted) for lv in levels], dtype=float)
    with pytest.raises(AssertionError):
        assert_lexicographic(
            Solution(
                x=x_weighted,
                violations=weighted_violations,
                met=weighted_violations < 1e-6,
                constraint_violation=0.0,
                status="weighted",
                iterations=0,
                solve_time=0.0,
                backend="weighted",
                backends_used=(),
                retried=False,
                fallback=False,
                qp_solves=0,
            ),
            lexls_reference(levels, 2)[1],
        )
    assert weighted_violations[0] > 1e-3  # the top priority is traded away


def test_hard_equality_constraints_are_met_and_reduce_the_problem():
    rng = np.random.default_rng(5)
    n = 6
    C = rng.standard_normal((2, n))
    d = rng.standard_normal(2)
    levels = [Level.equality(np.eye(n), rng.standard_normal(n))]
    sol = solve(levels, Level.equality(C, d))
    np.testing.assert_allclose(C @ sol.x, d, atol=1e-10)
    # reference: min |x - b| s.t. C x = d
    b = levels[0].lower
    x_ref = b - np.linalg.pinv(C) @ (C @ b - d)
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-9)


# ---------------------------------------------------------------- errors
def test_infeasible_hard_inequalities_raise():
    box = Level.box(2, 1.0, 2.0)
    row = Level.inequality([[1.0, 1.0]], upper=[0.5])
    with pytest.raises(InfeasibleConstraints):
        solve([Level.equality(np.eye(2), [0.0, 0.0])], [box, row])


def test_infeasible_hard_inequalities_raise_without_levels():
    with pytest.raises(InfeasibleConstraints):
        solve([], [Level.box(2, 1.0, 2.0), Level.inequality([[1.0, 1.0]], upper=[0.5])])


def test_inconsistent_hard_equalities_raise():
    hard = Level.equality([[1.0, 0.0], [1.0, 0.0]], [1.0, 2.0])
    with pytest.raises(InfeasibleConstraints, match="inconsistent"):
        solve([Level.equality(np.eye(2), [0.0, 0.0])], hard)


def test_unknown_backend_lists_the_available_ones():
    with pytest.raises(UnknownBackend) as info:
        HierarchySolver("cplex")
    for name in BACKENDS:
        assert name in str(info.value)
    assert isinstance(info.value, WbqpError)


def test_mismatched_sizes_and_bad_arguments_raise_invalid_input():
    with pytest.raises(InvalidInput, match="same number of variables"):
        solve([Level.equality(np.eye(2), [0.0, 0.0]), Level.equality(np.eye(3), np.zeros(3))])
    with pytest.raises(InvalidInput):
        solve([])
    with pytest.raises(InvalidInput):
        solve([np.eye(2)])  # type: ignore[list-item]


# ---------------------------------------------------------------- warm start, retries
@pytest.mark.parametrize("active_set", [True, False])
def test_warm_started_solves_equal_cold_solves_on_a_stream(active_set):
    stream = HierarchyStream(22, seed=3)
    warm = HierarchySolver("proxqp", active_set=active_set)
    qp_solves = closed_form = 0
    for tick in range(40):
        problem = stream.problem(tick)
        sol_warm = warm.solve(problem.levels, problem.constraints)
        sol_cold = HierarchySolver("proxqp", active_set=active_set, warm_start=False).solve(
            problem.levels, problem.constraints
        )
        np.testing.assert_allclose(sol_warm.x, sol_cold.x, atol=1e-6)
        np.testing.assert_allclose(sol_warm.violations, sol_cold.violations, atol=1e-6)
        assert sol_warm.constraint_violation <= 1e-7
        qp_solves += sol_warm.qp_solves
        closed_form += sol_warm.closed_form_solves
    if active_set:  # the warm active sets carry the stream: closed-form levels
        assert closed_form >= 40
    else:  # the stream really goes through the QPs
        assert qp_solves >= 1 and closed_form == 0


def test_active_set_path_matches_the_qp_path_on_a_stream():
    stream = HierarchyStream(22, seed=5)
    fast = HierarchySolver("proxqp")
    plain = HierarchySolver("proxqp", active_set=False)
    for tick in range(30):
        problem = stream.problem(tick)
        a = fast.solve(problem.levels, problem.constraints)
        b = plain.solve(problem.levels, problem.constraints)
        assert_lexicographic(a, b.violations)
        assert a.constraint_violation <= 1e-7


def test_qp_objects_are_reused_while_sizes_stay_and_rebuilt_when_they_change():
    """The ProxSuite backend keeps one QP object per slot while its sizes stay."""
    from wbqp.hierarchy.backends import make_backend

    backend = make_backend("proxqp")
    rng = np.random.default_rng(1)

    def qp(n, m):
        M = rng.standard_normal((n, n))
        C = rng.standard_normal((m, n))
        return M.T @ M + np.eye(n), rng.standard_normal(n), C, -np.ones(m), np.ones(m)

    first = backend.solve(0, *qp(4, 3), False)
    kept = backend._qps[0][0]
    second = backend.solve(0, *qp(4, 3), False)  # same sizes: the same object, warm
    assert first.ok and second.ok
    assert backend._qps[0][0] is kept
    assert backend.solve(0, *qp(4, 2), False).ok  # one row fewer: rebuilt
    assert backend._qps[0][0] is not kept
    rebuilt = backend._qps[0][0]
    assert backend.solve(0, *qp(4, 2), True).ok  # cold: rebuilt as well
    assert backend._qps[0][0] is not rebuilt


def test_qp_only_solves_each_level_qp_cold():
    """QP only: every level's QP is built anew (no closed form corrects a warm start)."""
    stream = HierarchyStream(10, seed=1)
    solver = HierarchySolver("proxqp", active_set=False)  # every level goes through a QP
    problem = stream.problem(0)
    solver.solve(problem.levels, problem.constraints)
    qps = {slot: entry[0] for slot, entry in solver._backend._qps.items()}
    assert qps
    solver.solve(stream.problem(1).levels, stream.problem(1).constraints)
    assert all(solver._backend._qps[slot][0] is not qp for slot, qp in qps.items())


class _FlakyBackend:
    """Wraps a backend: fails the first ``failures`` calls with PRIMAL_INFEASIBLE."""

    def __init__(self, inner, failures):
        self.inner = inner
        self.name = inner.name
        self.failures = failures
        self.calls = 0

    def reset(self):
        self.inner.reset()

    def solve(self, slot, H, g, C, lo, up, cold, feasible=False):
        self.calls += 1
        if self.calls <= self.failures:
            return QPResult(None, False, True, 1, "PROXQP_PRIMAL_INFEASIBLE")
        return self.inner.solve(slot, H, g, C, lo, up, cold, feasible)


def _problem_needing_a_qp():
    """A mixed hierarchy; the solvers of the retry tests send every level to the QP
    (``active_set=False``): the closed forms and the active-set search solve it without one."""
    rng = np.random.default_rng(100)
    return random_mixed_hierarchy(rng, 8)


def test_spurious_infeasibility_is_retried_cold():
    levels, constraints = _problem_needing_a_qp()
    reference = solve(levels, constraints)
    solver = HierarchySolver("proxqp", active_set=False)
    solver._backend = _FlakyBackend(solver._backend, failures=1)
    sol = solver.solve(levels, constraints)
    assert sol.retried and not sol.fallback
    assert sol.status == "solved_after_retry"
    assert any("failed" in event for event in sol.events)
    np.testing.assert_allclose(sol.x, reference.x, atol=1e-6)


@pytest.mark.skipif(len(BACKENDS) < 2, reason="needs a fallback backend")
def test_double_failure_goes_to_the_fallback_backend():
    levels, constraints = _problem_needing_a_qp()
    reference = solve(levels, constraints)
    solver = HierarchySolver("proxqp", active_set=False)
    solver._backend = _FlakyBackend(solver._backend, failures=2)
    sol = solver.solve(levels, constraints)
    assert sol.fallback and sol.status == "solved_by_fallback"
    assert solver.fallback_name in sol.backends_used
    assert_lexicographic(sol, reference.violations)


def test_total_failure_raises_solver_failure_never_returns_nan():
    levels, constraints = _problem_needing_a_qp()
    solver = HierarchySolver("proxqp", fallback=None, active_set=False)
    solver._backend = _FlakyBackend(solver._backend, failures=10**9)
    with pytest.raises(SolverFailure, match="could not be solved"):
        solver.solve(levels, constraints)


def test_non_finite_backend_output_is_rejected():
    levels, constraints = _problem_needing_a_qp()

    class NaNBackend(_FlakyBackend):
        def solve(self, slot, H, g, C, lo, up, cold, feasible=False):
            return QPResult(np.full(H.shape[0], np.nan), True, False, 1, "PROXQP_SOLVED")

    solver = HierarchySolver("proxqp", active_set=False)
    solver._backend = NaNBackend(solver._backend, 0)
    sol = solver.solve(levels, constraints)
    assert sol.fallback and np.all(np.isfinite(sol.x))


def test_solution_reports_metadata():
    levels, constraints = _problem_needing_a_qp()
    sol = solve(levels, constraints, active_set=False)
    assert sol.status == "solved" and sol.backend == "proxqp"
    assert sol.backends_used == ("proxqp",)
    assert sol.iterations > 0 and sol.solve_time > 0.0
    assert sol.level_names[0] == "main"
    assert sol.met.dtype == bool and sol.met.shape == (5,)
    assert "proxqp" in repr(sol)


# ---------------------------------------------------------------- fast path vs reference
@pytest.mark.parametrize(("n", "seed"), [(22, 0), (22, 7), (12, 2)])
def test_fast_path_matches_the_reference_closed_form_path(n, seed):
    """The lean closed-form path (wbqp.hierarchy.fast) against the reference one."""
    stream = HierarchyStream(n, seed=seed)
    lean = HierarchySolver("proxqp")
    reference = HierarchySolver("proxqp", fast_path=False)
    closed = 0
    for tick in range(60):
        problem = stream.problem(tick)
        a = lean.solve(problem.levels, problem.constraints)
        b = reference.solve(problem.levels, problem.constraints)
        np.testing.assert_allclose(a.x, b.x, atol=1e-7)
        np.testing.assert_allclose(a.violations, b.violations, atol=1e-8)
        assert a.constraint_violation <= 1e-7
        closed += a.closed_form_solves
    assert closed >= 60 * 3  # the stream really runs through the fast path


def test_fast_path_on_mixed_and_upper_levels_matches_the_reference():
    from wbqp.hierarchy.random_problems import LevelSpec

    specs = (
        LevelSpec(3, "equality"),
        LevelSpec(4, "interval", scale=2.0),
        LevelSpec(3, "upper", scale=2.0),
        LevelSpec(10, "equality", scale=1.5),
    )
    stream = HierarchyStream(10, seed=4, specs=specs)
    lean = HierarchySolver("proxqp")
    reference = HierarchySolver("proxqp", fast_path=False)
    for tick in range(40):
        problem = stream.problem(tick)
        levels = list(problem.levels)
        # One mixed level: the equality rows of level 0 joined to the interval rows.
        mixed = Level(
            np.vstack([levels[0].A, levels[1].A]),
            np.concatenate([levels[0].lower, levels[1].lower]),
            np.concatenate([levels[0].upper, levels[1].upper]),
        )
        hierarchy = [mixed, *levels[2:]]
        a = lean.solve(hierarchy, problem.constraints)
        b = reference.solve(hierarchy, problem.constraints)
        np.testing.assert_allclose(a.x, b.x, atol=1e-7)
        np.testing.assert_allclose(a.violations, b.violations, atol=1e-8)
        assert a.constraint_violation <= 1e-7


def test_cold_solves_on_singular_levels_are_exact():
    """Issue (a): a cold solve's QP answer is refined (and polished) to the exact optimum."""
    stream = HierarchyStream(22, seed=0)
    warm = HierarchySolver("proxqp")
    cold = HierarchySolver("proxqp", warm_start=False)
    for tick in range(300):
        problem = stream.problem(tick)
        a = warm.solve(problem.levels, problem.constraints)
        if tick in (0, 96, 200, 296):  # 296: ProxSuite alone is 4e-6 off at L4/L5
            b = cold.solve(problem.levels, problem.constraints)
            gap = np.abs(a.violations - b.violations) / np.maximum(1.0, a.violations)
            assert gap.max() <= 1e-6
            np.testing.assert_allclose(a.x, b.x, atol=1e-6)


def test_warm_iteration_budget_retries_cold_and_reports_it():
    """Issue (b): a warm ProxSuite solve past its budget is a failed attempt (MAX_ITER), and
    the cascade retries it cold (in events)."""
    from wbqp.hierarchy.backends import make_backend

    backend = make_backend("proxqp", {"warm_max_iter": 1})
    rng = np.random.default_rng(3)
    statuses = []
    for _ in range(6):
        M = rng.standard_normal((6, 6))
        C = rng.standard_normal((5, 6))
        H, g = M.T @ M + 1e-3 * np.eye(6), 10.0 * rng.standard_normal(6)
        result = backend.solve(0, H, g, C, -np.ones(5), np.ones(5), False)  # warm after the first
        statuses.append(result.status)
        if not result.ok:
            assert result.z is None
    assert any("MAX_ITER" in status for status in statuses[1:])

    class _Budget:
        """The backend's MAX_ITER on warm attempts, its answer on cold ones."""

        name = "proxqp"

        def __init__(self, inner):
            self.inner = inner

        def reset(self):
            self.inner.reset()

        def solve(self, slot, H, g, C, lo, up, cold, feasible=False):
            if not cold:
                return QPResult(None, False, False, 1, "PROXQP_MAX_ITER")
            return self.inner.solve(slot, H, g, C, lo, up, cold, feasible)

    levels, constraints = _problem_needing_a_qp()
    solver = HierarchySolver("proxqp", fast_path=False, active_set_steps=0)
    solver._backend = _Budget(solver._backend)
    sol = solver.solve(levels, constraints)
    if sol.qp_solves:  # (the reference closed forms may solve every level)
        assert sol.retried and any("MAX_ITER" in e for e in sol.events)
        assert_lexicographic(sol, solve(levels, constraints).violations)


@pytest.mark.parametrize("seed", range(5))
def test_factored_least_squares_of_a_rank_deficient_level_matches_the_rank_revealing_one(seed):
    """The fast path's ``(L K)^+`` shortcut for a rank-deficient ``M`` equals the pivoted-QR
    minimum-norm least squares of ``M N`` (what the reference computes)."""
    from wbqp.hierarchy import fast
    from wbqp.hierarchy.linalg import RowSpace

    rng = np.random.default_rng(seed)
    r, p, m, c = 17, 2, 4, 12
    M = rng.standard_normal((m, p)) @ rng.standard_normal((p, r))  # rank p < m rows
    N = np.linalg.qr(rng.standard_normal((r, c)))[0]
    rhs = rng.standard_normal(m)
    space = RowSpace(M, 1e-9, null_needed=True)
    assert space.rank == p
    w = fast._lstsq_factored(space, N, rhs, 1e-9)
    assert w is not None
    expected = RowSpace(M @ N, 1e-9).lstsq(rhs)
    np.testing.assert_allclose(w, expected, rtol=0, atol=1e-10 * (1 + np.abs(expected).max()))


def test_reused_hard_bounds_follow_a_changed_box():
    """The widened bounds of an unchanged hard box are reused; a changed box is not."""
    problem = HierarchyStream(12, seed=3).problem(0)
    box = problem.constraints[0]
    tight = Level(box.A, 0.5 * box.lower, 0.5 * box.upper, name="tight box")
    solver = HierarchySolver()
    for constraint in (box, box, tight, tight, box):
        got = solver.solve(problem.levels, constraint)
        fresh = HierarchySolver().solve(problem.levels, constraint)
        np.testing.assert_allclose(got.x, fresh.x, rtol=0, atol=1e-9)
        assert got.constraint_violation <= 1e-7
