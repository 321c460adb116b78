"""The cascade kernel's sums run side by side give the floats of one sum at a time.

``_rows_times_basis``, ``_matvec`` and ``_forward_rows`` compute four independent sums
together (so the processor overlaps them); each entry must still be its own sum in column
order, bit for bit (a row of ``A Z`` with at most one nonzero entry takes a shortcut with
the same floats): the closed loops' records and hashes depend on it. The inner kernels have
no Python wrapper, so small jitted callers run them here, next to the plain loops they
replace.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.hierarchy import kernels

numba = pytest.importorskip("numba")


@numba.njit(cache=False)
def _side_by_side(A, Zt, x, L, B):  # pragma: no cover - compiled
    return (
        kernels._rows_times_basis(A, Zt),
        kernels._matvec(A, x),
        kernels._forward_rows(L, B),
    )


@numba.njit(cache=False)
def _one_at_a_time(A, Zt, x, L, B):  # pragma: no cover - compiled
    m, n = A.shape
    r = Zt.shape[0]
    M = np.empty((m, r))
    for i in range(m):
        for j in range(r):
            s = 0.0
            for t in range(n):
                s += A[i, t] * Zt[j, t]
            M[i, j] = s
    v = np.empty(m)
    for i in range(m):
        s = 0.0
        for t in range(n):
            s += A[i, t] * x[t]
        v[i] = s
    k, p = B.shape
    X = np.empty((k, p))
    for q in range(k):
        for i in range(p):
            s = B[q, i]
            for j in range(i):
                s -= L[i, j] * X[q, j]
            X[q, i] = s / L[i, i]
    return M, v, X


SIZES = [(1, 1, 1, 1), (3, 5, 7, 3), (4, 8, 39, 4), (13, 27, 39, 39)]
"""``(m, r, n, k)``: below, at and past the blocks of four (the ik set's last)."""


@pytest.mark.parametrize("m, r, n, k", SIZES)
def test_side_by_side_sums_are_the_plain_sums(m: int, r: int, n: int, k: int) -> None:
    rng = np.random.default_rng(m + 10 * r + 100 * k)
    A = rng.standard_normal((m, n))
    Zt = rng.standard_normal((r, n))
    x = rng.standard_normal(n)
    if m >= 3:  # rows of one entry or none (box, posture), whose products may be -0.0
        A[0] = 0.0
        A[0, n - 1] = -1.0
        A[1] = 0.0
        A[2] = 0.0
        A[2, 0] = 2.5
        Zt[0, n - 1] = 0.0  # -1.0 * 0.0 = -0.0, summed: +0.0
        Zt[-1, 0] = -0.0
        x[0] = -0.0
    L = np.tril(rng.standard_normal((r, r))) + 3.0 * np.eye(r)
    B = rng.standard_normal((k, r))
    got = _side_by_side(A, Zt, x, L, B)
    want = _one_at_a_time(A, Zt, x, L, B)
    for g, w in zip(got, want):
        assert g.tobytes() == w.tobytes()  # signed zeros included
    # and they are the products they stand for
    np.testing.assert_allclose(got[0], A @ Zt.T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1], A @ x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[2] @ L.T, B, rtol=0, atol=1e-12)
