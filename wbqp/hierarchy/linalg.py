"""Small dense factorisations of the cascade, called through LAPACK directly.

``numpy.linalg`` spends 15-40 us of Python and workspace overhead on a 5x15 SVD; the LAPACK
routines behind ``scipy.linalg.lapack`` cost 3-5 us for the same sizes, and a QR with column
pivoting (``dgeqp3``) is several times cheaper than an SVD. The rank decisions keep the *absolute*
cutoff (docs/math.md, "The strict hierarchy of QPs"; a relative one gave huge steps on
rank-deficient levels): the pivoted QR decides when its diagonal is clearly on one side of the
cutoff, and an SVD decides otherwise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]

_dgeqp3 = lapack.dgeqp3
_dorgqr = lapack.dorgqr
_dormqr = lapack.dormqr
_dtrtrs = lapack.dtrtrs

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
        null_needed: :meth:`null` will be asked for: :meth:`lstsq` then forms the whole
            ``Q`` at once (otherwise only the columns it needs).
    """

    __slots__ = ("_L", "_Q", "_full", "_perm", "_qr", "_r", "_tau", "min_pivot", "rank")

    def __init__(self, M: FloatArray, tol: float, null_needed: bool = False) -> None:
        m, r = M.shape
        self._r = r
        self._full = null_needed
        self._L: FloatArray | None = None
        self._Q: FloatArray | None = None
        # Smallest kept diagonal entry of the pivoted QR (None: SVD or no kept direction).
        self.min_pivot: float | None = None
        self._qr: FloatArray | None = None
        self._tau: FloatArray | None = None
        self._perm: NDArray[np.intc] | None = None
        if m == 0 or r == 0:
            self.rank = 0
            self._Q = np.eye(r)
            self._L = np.zeros((m, 0))
            return
        # An explicit copy is cheaper than f2py's defensive one (M is kept for the SVD).
        # Positional arguments (f2py parses keywords slowly): lwork, overwrite_a.
        qr, jpvt, tau, _, info = _dgeqp3(M.T.copy(order="F"), 3 * (m + 1), 1)
        if info == 0:
            p = 0
            kept = None
            for d in np.abs(qr.diagonal()).tolist():
                # A diagonal within the factor _AMBIGUITY of tol (either side): the rank is
                # ambiguous and the SVD decides.
                if d > tol:
                    if d < tol * _AMBIGUITY:
                        break
                    p += 1
                    if kept is None or d < kept:
                        kept = d
                elif d > tol / _AMBIGUITY:
                    break
            else:
                k = min(m, r)
                self.rank = p
                self.min_pivot = kept
                self._qr = qr
                self._tau = tau if tau.shape[0] == k else tau[:k]
                self._perm = jpvt  # 1-based (LAPACK); see solve_L
                return
        self._from_svd(M, tol)

    def _from_svd(self, M: FloatArray, tol: float) -> None:
        U, s, Vt = np.linalg.svd(M, full_matrices=True)
        p = int(np.count_nonzero(s > tol))
        self.rank = p
        self._Q = Vt.T
        self._L = U[:, :p] * s[:p]

    @property
    def Q(self) -> FloatArray:
        """The orthogonal ``r x r`` factor (formed on first use)."""
        Q = self._Q
        if Q is None:
            qr, tau = self._qr, self._tau
            assert qr is not None and tau is not None
            r, m = qr.shape
            if m < r:
                full = np.empty((r, r), order="F")
                full[:, :m] = qr
            else:
                full = qr[:, :r].copy(order="F")
            Q, _, info = _dorgqr(full, tau, 3 * r, 1)  # lwork, overwrite_a
            if info != 0:  # pragma: no cover - LAPACK argument errors only
                raise np.linalg.LinAlgError(f"dorgqr failed (info {info})")
            self._Q = Q
        return Q

    def rotate(self, Z: FloatArray) -> FloatArray:
        """``Z Q`` in Fortran order (one ``dormqr`` when ``Q`` is not formed), ``Z``: ``(n, r)``."""
        qr, tau = self._qr, self._tau
        if self._Q is not None or qr is None or tau is None:
            return self.Q.T.dot(Z.T).T
        ZQ, _, info = _dormqr("R", "N", qr[:, : tau.shape[0]], tau, Z, max(1, Z.shape[0]))
        if info != 0:  # pragma: no cover - LAPACK argument errors only
            raise np.linalg.LinAlgError(f"dormqr failed (info {info})")
        return np.asarray(ZQ)

    def null(self) -> FloatArray:
        """Orthonormal basis of ``null(M)``, shape ``(r, r - p)``."""
        if self.rank == self._r:
            return np.zeros((self._r, 0))
        return self.Q[:, self.rank :]

    def lstsq(self, rhs: FloatArray) -> FloatArray:
        """Minimum-norm ``argmin_y |M y - rhs|`` (within the numerical rank)."""
        p = self.rank
        if p == 0:
            return np.zeros(self._r)
        Q = self.Q if self._full else self._Q
        if Q is not None:
            Q1 = Q[:, :p]
        else:  # only the first p columns: H_1 ... H_p applied to them (H_j, j > p, fix them)
            qr, tau = self._qr, self._tau
            assert qr is not None and tau is not None
            Q1, _, info = _dorgqr(qr[:, :p].copy(order="F"), tau[:p], 3 * p, 1)
            if info != 0:  # pragma: no cover - LAPACK argument errors only
                return self.Q[:, :p].dot(self.solve_L(rhs))
        return Q1.dot(self.solve_L(rhs))

    def solve_L(self, rhs: FloatArray) -> FloatArray:
        """``argmin_a |L a - rhs|`` (``M = L Q_1^T``, ``L`` of full column rank)."""
        p = self.rank
        qr, perm = self._qr, self._perm
        if qr is not None and perm is not None:
            if p == qr.shape[1]:  # M of full row rank: L = P R^T, R upper triangular
                # lower, trans, unitdiag, lda, overwrite_b
                return _dtrtrs(qr, rhs.take(perm - 1), 0, 1, 0, qr.shape[0], 1)[0]
            L = (qr[:p] * _upper_mask(p, qr.shape[1])).T  # temporaries: LAPACK may overwrite
            # trans, lwork, overwrite_a, overwrite_b
            x = lapack.dgels(L, rhs.take(perm - 1), "N", 2 * p, 1, 1)[1]
        else:
            assert self._L is not None
            x = lapack.dgels(self._L, rhs)[1]
        return x[:p]


_MASKS: dict[tuple[int, int], FloatArray] = {}


def _upper_mask(p: int, m: int) -> FloatArray:
    """0/1 matrix of shape ``(p, m)`` selecting the upper trapezoid (cached per shape)."""
    mask = _MASKS.get((p, m))
    if mask is None:
        mask = np.triu(np.ones((p, m)))
        mask.setflags(write=False)
        _MASKS[(p, m)] = mask
    return mask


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
