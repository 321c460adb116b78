"""The lean closed-form path (wbqp.hierarchy.fast) and its helpers, piece by piece."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import lapack

from wbqp.hierarchy import HierarchySolver, Level, fast
from wbqp.hierarchy.cascade import _violations
from wbqp.hierarchy.linalg import RowSpace
from wbqp.hierarchy.random_problems import HierarchyStream


@pytest.mark.parametrize("seed", range(3))
def test_stacked_violations_match_the_per_level_norms(seed):
    """Empty levels, one-sided and free rows, with and without a hard block."""
    rng = np.random.default_rng(seed)
    for _ in range(50):
        n = 4
        levels = []
        for _ in range(int(rng.integers(1, 5))):
            m = int(rng.integers(0, 3))
            lower = rng.standard_normal(m)
            upper = lower + np.abs(rng.standard_normal(m)) * rng.integers(0, 2, m)
            lower[rng.random(m) < 0.3] = -np.inf
            upper[rng.random(m) < 0.3] = np.inf
            levels.append(Level(rng.standard_normal((m, n)), lower, upper))
        hard = [Level.box(n, -0.5, 0.5)] if rng.random() < 0.5 else []
        x = rng.standard_normal(n)
        norms, worst = _violations(levels, hard, x)
        np.testing.assert_allclose(norms, [lv.violation_norm(x) for lv in levels], atol=1e-14)
        expected = max((float(c.violation(x).max()) for c in hard), default=0.0)
        assert worst == pytest.approx(expected, abs=1e-14)


@pytest.mark.parametrize(("m", "r", "rank"), [(5, 15, 5), (3, 17, 2), (22, 10, 10), (2, 6, 1)])
def test_rotate_is_Z_times_the_orthogonal_factor(m, r, rank):
    rng = np.random.default_rng(m + r)
    M = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, r))
    Z = np.linalg.qr(rng.standard_normal((r + 7, r)))[0]
    space = RowSpace(M, 1e-9, null_needed=True)
    rotated = space.rotate(Z)  # before Q is formed: one dormqr
    assert rotated.flags.f_contiguous
    np.testing.assert_allclose(rotated, Z @ space.Q, atol=1e-13)
    np.testing.assert_allclose(space.rotate(Z), Z @ space.Q, atol=1e-13)  # Q formed


@pytest.mark.parametrize("seed", range(4))
def test_row_space_rank_decision_is_the_pivot_rule(seed):
    """Rank and smallest kept pivot of the pivoted QR, or the SVD when a pivot is within the
    ambiguity factor of the cutoff, as the straightforward rule on its diagonal says."""
    rng = np.random.default_rng(seed)
    tol = 1e-9
    factors = [1e-7, 1e-3, 0.5, 2.0, 1e3, 1e5, 1e9]
    for _ in range(30):
        m, r = int(rng.integers(1, 7)), int(rng.integers(4, 10))
        k = min(m, r)
        s = tol * rng.choice(factors, k)
        s[: int(rng.integers(0, k + 1))] = 1.0 + rng.random()
        U = np.linalg.qr(rng.standard_normal((m, m)))[0][:, :k]
        V = np.linalg.qr(rng.standard_normal((r, r)))[0][:, :k]
        M = (U * s) @ V.T
        diag = np.abs(np.diag(lapack.dgeqp3(M.T.copy(order="F"), 3 * (m + 1), 1)[0]))  # as RowSpace
        space = RowSpace(M, tol)
        if np.any((diag > tol / 1e3) & (diag < tol * 1e3)):
            assert space.min_pivot is None  # the SVD decided
            assert space.rank == np.count_nonzero(np.linalg.svd(M, compute_uv=False) > tol)
        else:
            kept = diag[diag > tol]
            assert space.rank == kept.size
            assert space.min_pivot == (kept.min() if kept.size else None)


def test_min_norm_solution_and_its_rank_test():
    rng = np.random.default_rng(0)
    G = rng.standard_normal((3, 8))
    h = rng.standard_normal(3)
    b = fast._min_norm(G, h)
    assert b is not None
    np.testing.assert_allclose(b, np.linalg.pinv(G) @ h, atol=1e-12)
    one = fast._min_norm(G[:1], h[:1])  # a single row: closed form
    assert one is not None
    np.testing.assert_allclose(one, np.linalg.pinv(G[:1]) @ h[:1], atol=1e-12)
    assert fast._min_norm(np.zeros((1, 8)), h[:1]) is None
    dependent = np.vstack([G, G[0] + G[1]])
    assert fast._min_norm(dependent, np.append(h, h[0] + h[1])) is None
    assert fast._min_norm(1e-7 * G, h, floor=1e-6) is None  # below an absolute floor


def test_square_held_rows_give_the_solution_and_the_multipliers():
    rng = np.random.default_rng(1)
    G = rng.standard_normal((6, 6)) + 3 * np.eye(6)
    B = rng.standard_normal((9, 6))
    h = rng.standard_normal(6)
    t = rng.standard_normal(9)
    solved = fast._square(G.T.copy(order="F"), h.copy(), B, t, False)
    assert solved is not None
    y, lam = solved
    np.testing.assert_allclose(y, np.linalg.solve(G, h), atol=1e-12)
    np.testing.assert_allclose(lam, np.linalg.solve(G.T, B.T @ (B @ y - t)), atol=1e-10)
    singular = G.copy()
    singular[5] = singular[4]
    assert fast._square(singular.T.copy(order="F"), h.copy(), B, t, False) is None


def test_every_closed_form_path_runs_and_matches_the_reference(monkeypatch):
    """Decoupled, stacked, coupled and square solves all occur on the n = 22 stream, and
    the lean path's answers equal the reference path's."""
    used: dict[str, int] = {}

    def counting(name):
        original = getattr(fast, name)

        def wrapper(*args):
            out = original(*args)
            if out is not None:
                used[name] = used.get(name, 0) + 1
            return out

        monkeypatch.setattr(fast, name, wrapper)

    for name in ("_decoupled", "_stacked", "_coupled", "_square"):
        counting(name)
    stream = HierarchyStream(22, seed=2)  # a stream on which all four occur
    lean = HierarchySolver("proxqp", compiled=False)  # the Python lean path (fast.*)
    reference = HierarchySolver("proxqp", fast_path=False)
    for tick in range(40):
        problem = stream.problem(tick)
        a = lean.solve(problem.levels, problem.constraints)
        b = reference.solve(problem.levels, problem.constraints)
        np.testing.assert_allclose(a.x, b.x, atol=1e-7)
        np.testing.assert_allclose(a.violations, b.violations, atol=1e-8)
    assert set(used) == {"_decoupled", "_stacked", "_coupled", "_square"}, used


def test_hard_box_excluding_the_origin_is_reused_with_its_feasibility():
    """The memo of the hard box also keeps whether x = 0 meets it (here it does not)."""
    problem = HierarchyStream(12, seed=5).problem(0)
    box = Level.box(12, 0.1, 1.0)
    solver = HierarchySolver()
    for _ in range(3):
        got = solver.solve(problem.levels, box)
        fresh = HierarchySolver().solve(problem.levels, box)
        np.testing.assert_allclose(got.x, fresh.x, atol=1e-9)
        assert got.constraint_violation <= 1e-7
        assert np.all(got.x >= 0.1 - 1e-7)


def test_hard_block_with_a_free_row_is_not_memoised_wrongly():
    """A hard row without bounds is dropped when pushed; reusing the block stays correct."""
    problem = HierarchyStream(12, seed=6).problem(0)
    A = np.vstack([np.eye(12), np.ones((1, 12))])
    lower = np.append(np.full(12, -1.0), -np.inf)
    upper = np.append(np.full(12, 1.0), np.inf)
    hard = Level(A, lower, upper)
    solver = HierarchySolver()
    first = solver.solve(problem.levels, hard)
    again = solver.solve(problem.levels, hard)
    np.testing.assert_allclose(again.x, first.x, atol=1e-9)
    np.testing.assert_allclose(again.x, HierarchySolver().solve(problem.levels, hard).x, atol=1e-9)
