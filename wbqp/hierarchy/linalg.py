"""Small dense factorisations of the cascade, called through LAPACK directly.

``numpy.linalg`` spends 15-40 us of Python and workspace overhead on a 5x15 SVD; the LAPACK
routines behind ``scipy.linalg.lapack`` cost 3-5 us for the same sizes, and a QR with column
pivoting (``dgeqp3``) is several times cheaper than an SVD. The rank decisions keep the
*absolute* cutoff of DESIGN.md (a relative one gave huge steps on rank-deficient levels):
the pivoted QR decides when its diagonal is clearly on one side of the cutoff, and an SVD
decides otherwise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]

_AMBIGUITY = 1e3
"""A pivoted-QR diagonal within this factor of the cutoff is re-decided by an SVD."""


class RowSpace:
    """Range and null space of ``M^T`` for an ``(m, r)`` matrix ``M`` of rank ``p``.

    ``M = L Q_1^T`` with ``Q_1`` the first ``p`` columns of an orthogonal ``Q`` (``r x r``)
    and ``L`` (``m x p``) of full column rank; the last ``r - p`` columns of ``Q`` span
    ``null(M)``. Built from a pivoted QR of ``M^T`` or, when the rank is ambiguous, an SVD.

    Args:
        M: The matrix, shape ``(m, r)``.
        tol: Absolute cutoff: directions with singular value ``<= tol`` count as rank loss.
    """

    __slots__ = ("Q", "_L", "_perm", "_qr", "rank")

    def __init__(self, M: FloatArray, tol: float) -> None:
        m, r = M.shape
        self._qr: FloatArray | None = None
        self._perm: NDArray[np.intc] | None = None
        self._L: FloatArray | None = None
        if m == 0 or r == 0:
            self.rank = 0
            self.Q = np.eye(r)
            self._L = np.zeros((m, 0))
            return
        if not self._from_pivoted_qr(M, tol):
            self._from_svd(M, tol)

    def _from_pivoted_qr(self, M: FloatArray, tol: float) -> bool:
        m, r = M.shape
        qr, jpvt, tau, _, info = lapack.dgeqp3(M.T)
        if info != 0:
            return False
        k = min(m, r)
        low, high = tol / _AMBIGUITY, tol * _AMBIGUITY
        p = 0
        for d in np.abs(qr.diagonal()[:k]).tolist():
            if low < d < high:
                return False
            p += d > tol
        if m < r:
            full = np.zeros((r, r), order="F")
            full[:, :m] = qr
        else:
            full = qr[:, :r]
        Q, _, info = lapack.dorgqr(full, tau[:k])
        if info != 0:
            return False
        self.rank = p
        self.Q = Q
        self._qr = qr
        self._perm = jpvt - 1
        return True

    def _from_svd(self, M: FloatArray, tol: float) -> None:
        U, s, Vt = np.linalg.svd(M, full_matrices=True)
        p = int(np.count_nonzero(s > tol))
        self.rank = p
        self.Q = Vt.T
        self._L = U[:, :p] * s[:p]

    def null(self) -> FloatArray:
        """Orthonormal basis of ``null(M)``, shape ``(r, r - p)``."""
        return self.Q[:, self.rank :]

    def lstsq(self, rhs: FloatArray) -> FloatArray:
        """Minimum-norm ``argmin_y |M y - rhs|`` (within the numerical rank)."""
        p = self.rank
        if p == 0:
            return np.zeros(self.Q.shape[0])
        return self.Q[:, :p] @ self._solve_L(rhs)

    def _solve_L(self, rhs: FloatArray) -> FloatArray:
        """``argmin_a |L a - rhs|`` (``L`` has full column rank)."""
        p = self.rank
        qr, perm = self._qr, self._perm
        if qr is not None and perm is not None:
            if p == qr.shape[1]:  # M of full row rank: L = P R^T, R upper triangular
                a, _ = lapack.dtrtrs(qr[:p, :p], rhs[perm], trans=1)
                return np.asarray(a)
            R = np.triu(qr[:p])
            L = R.T
            b = rhs[perm]
        else:
            assert self._L is not None
            L, b = self._L, rhs
        _, x, _ = lapack.dgels(L, b)[:3]
        return np.asarray(x[:p])


def orthogonal_complement(G: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """QR of ``G^T`` (``G`` is ``(a, r)`` with ``a <= r``): ``G^T = Q_1 R``, ``Q = [Q_1 N]``.

    Returns ``(Q_1, R, N)`` (``R``: only its upper triangle is meaningful), or None when
    ``G`` is not of clearly full row rank (the caller then leaves the problem to a QP).
    """
    a, r = G.shape
    if a > r:
        return None
    qr, tau, _, info = lapack.dgeqrf(G.T)
    if info != 0:
        return None
    diag = np.abs(qr.diagonal()).tolist()
    if min(diag) <= 1e-8 * max(1.0, max(diag)):
        return None
    full = np.zeros((r, r), order="F")
    full[:, :a] = qr
    Q, _, info = lapack.dorgqr(full, tau)
    if info != 0:
        return None
    return Q[:, :a], qr[:a], Q[:, a:]


def solve_upper(R: FloatArray, b: FloatArray, transpose: bool = False) -> FloatArray:
    """``R^{-1} b`` (or ``R^{-T} b``) for the upper triangle of ``R``."""
    x, _ = lapack.dtrtrs(R, b, trans=1 if transpose else 0)
    return np.asarray(x)
