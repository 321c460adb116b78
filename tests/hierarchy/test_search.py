"""The warm-started dual active-set search (wbqp.hierarchy.search) against a reference QP."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse

from wbqp.hierarchy import fast
from wbqp.hierarchy.active_set import PRIMAL_TOLERANCE, ActiveSet
from wbqp.hierarchy.linalg import RowSpace
from wbqp.hierarchy.search import find_active_set

SV_TOL = 1e-9


def level_problem(rng, n=12, r=9, k=16, m=5, rank=None, identity=False):
    """A level in ``y`` with rows in force that bind: ``lo <= C Z y <= up``, ``y = 0`` inside."""
    Z = np.linalg.qr(rng.standard_normal((n, r)))[0]
    C = rng.standard_normal((k, n))
    lo = -rng.uniform(0.05, 0.5, k)
    up = rng.uniform(0.05, 0.5, k)
    LU = np.column_stack([lo, up])
    scale = PRIMAL_TOLERANCE * (1.0 + np.abs(LU))
    rows = fast.InForce(C, LU, lo - scale[:, 0], up + scale[:, 1])
    if identity:
        return rows, None, 3.0 * rng.standard_normal(r), Z
    rank = m if rank is None else rank
    M = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, r))
    rhs = 3.0 * rng.standard_normal(m)
    return rows, M, rhs, Z


def reference_cost(rows, M, rhs, Z):
    """``min 1/2 |M y - rhs|^2`` (or ``1/2 |y - rhs|^2``) under the rows, by clarabel."""
    G = rows.C @ Z
    r = Z.shape[1]
    P = np.eye(r) if M is None else M.T @ M + 1e-13 * np.eye(r)
    q = -rhs if M is None else -M.T @ rhs
    y = qpsolvers.solve_qp(
        scipy.sparse.csc_matrix(P),
        q,
        scipy.sparse.csc_matrix(np.vstack([G, -G])),
        np.concatenate([rows.LU[:, 1], -rows.LU[:, 0]]),
        solver="clarabel",
        tol_gap_abs=1e-12,
        tol_gap_rel=1e-12,
        tol_feas=1e-12,
    )
    assert y is not None
    return cost(M, rhs, y)


def cost(M, rhs, y):
    residual = y - rhs if M is None else M @ y - rhs
    return 0.5 * float(residual @ residual)


def closed_form(rows, M, rhs, Z, guess):
    """The lean path's exact solve on ``guess``, KKT-checked without corrections."""
    space = None if M is None else RowSpace(M, SV_TOL, null_needed=True)
    x0 = np.zeros(Z.shape[0])
    k = rows.C.shape[0]
    return fast.solve_level(rows, np.zeros(k), M, rhs, space, None, x0, Z, None, guess, SV_TOL, 0)


CASES = [
    {"identity": True},
    {},  # full-rank cost rows, fewer than the variables (a semidefinite cost)
    {"m": 12, "r": 9},  # more cost rows than variables (a definite cost)
    {"m": 6, "rank": 3},  # dependent cost rows
]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("seed", range(6))
def test_cold_search_finds_a_set_that_passes_the_exact_kkt_check(case, seed):
    rng = np.random.default_rng(seed)
    rows, M, rhs, Z = level_problem(rng, **case)
    found = find_active_set(rows, np.zeros(rows.C.shape[0]), M, rhs, Z, None, 60)
    assert found is not None
    result = closed_form(rows, M, rhs, Z, found)
    assert result is not None  # the set is optimal as it stands
    y = Z.T @ result.x
    assert cost(M, rhs, y) <= reference_cost(rows, M, rhs, Z) + 1e-8
    assert found.size >= 1  # the rows really bind


@pytest.mark.parametrize("case", CASES)
def test_warm_search_from_the_optimal_or_a_nearby_set_finds_the_same_set(case):
    rng = np.random.default_rng(11)
    rows, M, rhs, Z = level_problem(rng, **case)
    k = rows.C.shape[0]
    cold = find_active_set(rows, np.zeros(k), M, rhs, Z, None, 60)
    assert cold is not None and cold.size >= 2
    assert find_active_set(rows, np.zeros(k), M, rhs, Z, None, 2) is None  # cold needs more
    again = find_active_set(rows, np.zeros(k), M, rhs, Z, cold, 1)  # at the optimum: one step
    assert again is not None
    # Perturbed: one held row dropped, one free row held at its lower bound.
    held = set(cold.held.tolist())
    extra = next(i for i in range(k) if i not in held)
    for warm in (cold, ActiveSet(np.sort(np.append(cold.lower[1:], extra)), cold.upper)):
        found = find_active_set(rows, np.zeros(k), M, rhs, Z, warm, 60)
        assert found is not None
        np.testing.assert_array_equal(found.lower, cold.lower)
        np.testing.assert_array_equal(found.upper, cold.upper)


def test_the_search_is_a_pure_function_of_its_inputs():
    rng = np.random.default_rng(3)
    rows, M, rhs, Z = level_problem(rng)
    k = rows.C.shape[0]
    first = find_active_set(rows, np.zeros(k), M, rhs, Z, None, 60)
    assert first is not None
    for _ in range(3):
        again = find_active_set(rows, np.zeros(k), M, rhs, Z, None, 60)
        assert again is not None
        assert again.lower.tobytes() == first.lower.tobytes()
        assert again.upper.tobytes() == first.upper.tobytes()


def test_the_search_gives_up_within_its_budget():
    rng = np.random.default_rng(4)
    rows, M, rhs, Z = level_problem(rng)
    k = rows.C.shape[0]
    assert find_active_set(rows, np.zeros(k), M, rhs, Z, None, 1) is None
    assert find_active_set(rows, np.zeros((0,)), M, rhs, Z[:, :0], None, 10) is None
