r"""A bounded, warm-started active-set search for a cascade level without inequality rows.

The level (:mod:`.active_set`, in the reduced variable ``y``, ``x = x0 + Z y``)::

    minimise    1/2 |B y - t|^2          (B = M; or B = I: the final step)
    subject to  lo <= G y <= up          (G = C Z: the rows in force, shifted to y)

When the sets stored from the previous ticks fail their KKT check, the lean path's
corrections (add every violated row, drop every wrong-sign multiplier) can wander on a level
whose binding set moves a lot from tick to tick (a saturated, near-singular task chattering
between velocity limits), and a QP would decide. This module finds the set instead with the
dual active-set method of Goldfarb and Idnani (Math. Programming 27, 1983), warm-started
from a stored set: each step adds a violated row or drops a row whose multiplier reaches
zero, so a set that is a few rows off costs a few steps.

It works on the slightly regularised cost ``1/2 |B y - t|^2 + eps/2 |y|^2`` (``eps`` =
:data:`REGULARIZATION` times the largest diagonal entry of ``B^T B``; none for ``B = I``),
whose minimiser is unique and, as ``eps -> 0``, the minimum-norm optimum of the level.
With ``H = B^T B + eps I = L L^T`` and ``v = L^T y`` the level is a least-distance problem::

    minimise 1/2 |v - c|^2   subject to   lo <= U^T v <= up,   c = L^{-1} B^T t,  U = L^{-1} G^T,

for which the method is short: with the working rows ``N`` (signed columns of ``U``, each
held at its bound ``b``), ``v = c + N mu`` and ``mu >= 0``; adding a violated row ``a`` moves
``v`` along ``z = (I - N (N^T N)^{-1} N^T) a`` while the multipliers change by
``-(N^T N)^{-1} N^T a`` per unit of the new one.

The search only proposes the set: the caller solves the exact (unregularised) level on it in
closed form and checks its KKT conditions. Every operation is a fixed sequence of LAPACK /
numpy calls on the level's data, so the set found is the same in every process. The search
is bounded (``max_steps``); a degenerate step gives up, and the caller falls back to its QP.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from .active_set import ActiveSet
from .fast import InForce

FloatArray = NDArray[np.float64]

_dpotrf = lapack.dpotrf
_dposv = lapack.dposv
_dtrtrs = lapack.dtrtrs

REGULARIZATION = 1e-9
"""Relative weight ``eps`` of the search's ``|y|^2`` term (see the module docstring)."""
_DEPENDENT = 1e-12
"""A row whose component outside the working rows has ``|z|^2 <= _DEPENDENT |a|^2`` depends
on them (only multipliers move when it is added)."""
_INFINITY = float("inf")


def find_active_set(
    rows: InForce,
    cx0: FloatArray,
    M: FloatArray | None,
    rhs: FloatArray,
    Z: FloatArray,
    warm: ActiveSet | None,
    max_steps: int,
) -> ActiveSet | None:
    """The optimal active set of the level by the dual active-set method (None: gave up).

    Args:
        rows: The rows in force (held at ``rows.LU``; violated beyond ``rows.lower/upper``).
        cx0: ``C x0``.
        M: Cost rows ``B`` in ``y`` (None: the identity, the final step).
        rhs: ``t``.
        Z: The current basis ``(n, r)``.
        warm: A set to start from (its rows in force; level rows are not used), or None.
        max_steps: Most steps tried (each: one small Cholesky solve).

    Returns:
        The working set at the minimiser (rows held at their lower / upper bound), or None
        when the search did not conclude within ``max_steps`` or met a degenerate step.
    """
    r = Z.shape[1]
    k = rows.C.shape[0]
    if not k or not r:
        return None
    problem = _least_distance(rows, cx0, M, rhs, Z)
    if problem is None:
        return None
    U, c = problem
    hold = (rows.LU[:, 0] - cx0, rows.LU[:, 1] - cx0)
    check = (rows.lower - cx0, rows.upper - cx0)
    work: list[int] = []
    sides: list[int] = []  # 0: lower bound (a = u_i), 1: upper bound (a = -u_i)
    if warm is not None and warm.size:
        work = [*warm.lower.tolist(), *warm.upper.tolist()]
        sides = [0] * warm.lower.size + [1] * warm.upper.size
    state = _State(U, c, hold, work, sides)
    if not state.restore_dual_feasibility(max_steps):
        return None
    steps = state.steps
    while True:
        row, side = state.most_violated(check)
        if row < 0:
            held = np.array(state.work, dtype=np.intp)
            at = np.array(state.sides, dtype=np.intp)
            return ActiveSet(np.sort(held[at == 0]), np.sort(held[at == 1]))
        steps = state.add(row, side, max_steps, steps)
        if steps < 0:
            return None


def _least_distance(
    rows: InForce, cx0: FloatArray, M: FloatArray | None, rhs: FloatArray, Z: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """``U = L^{-1} G^T`` (r, k) and ``c = L^{-1} B^T t`` (None: the factorisation failed)."""
    r = Z.shape[1]
    GT = rows.C.dot(Z).T  # (r, k), Fortran order
    if M is None:
        return np.asarray(GT), rhs.copy()
    H = M.T.dot(M)
    top = float(H.diagonal().max())
    H.flat[:: r + 1] += REGULARIZATION * top if top > 0.0 else 1.0
    L, info = _dpotrf(H, 1, 0, 1)  # lower, clean, overwrite_a
    if info != 0:
        return None
    U, info = _dtrtrs(L, GT, 1, 0, 0, r, 0)  # lower, trans, unitdiag, lda, overwrite_b
    if info != 0:
        return None
    c, info = _dtrtrs(L, rhs.dot(M), 1, 0, 0, r, 1)
    if info != 0:
        return None
    return U, c


class _State:
    """The iterate ``v = c + N mu`` of the dual method, its working rows and multipliers."""

    def __init__(
        self,
        U: FloatArray,
        c: FloatArray,
        hold: tuple[FloatArray, FloatArray],
        work: list[int],
        sides: list[int],
    ) -> None:
        self.U = U
        self.c = c
        self.hold = hold
        self.work = work
        self.sides = sides
        self.steps = 0
        self.v = c
        self.mu = np.zeros(0)
        self.free = np.ones(U.shape[1], dtype=bool)
        self.free[work] = False
        self.N = np.zeros((U.shape[0], 0))
        self.gram: FloatArray | None = None  # Cholesky factor of N^T N
        self._half: FloatArray | None = None  # L^{-1} b of the last _solve
        self.dependent = -1  # set by _columns

    # ---------------------------------------------------------------- working set algebra
    def _columns(self) -> None:
        """``N`` (signed columns) and the Cholesky factor of ``N^T N`` (None: dependent)."""
        if not self.work:
            self.N = np.zeros((self.U.shape[0], 0))
            self.gram = None
            return
        signs = 1.0 - 2.0 * np.array(self.sides, dtype=np.float64)
        self.N = self.U[:, self.work] * signs
        factor, info = _dpotrf(self.N.T.dot(self.N), 1, 0, 1)
        self.gram = factor if info == 0 else None
        self.dependent = info - 1 if info > 0 else -1  # first row dependent on those before

    def _solve(self, b: FloatArray) -> FloatArray | None:
        """``(N^T N)^{-1} b`` through the Cholesky factor (keeps ``L^{-1} b`` in ``_half``)."""
        if self.gram is None:
            return None
        w, info = _dtrtrs(self.gram, b, 1, 0, 0, self.gram.shape[0], 0)
        if info != 0:
            return None
        self._half = w
        w, info = _dtrtrs(self.gram, w.copy(), 1, 1, 0, self.gram.shape[0], 1)
        return None if info != 0 else w

    def _append(self, a: FloatArray, half: FloatArray | None, zz: float) -> None:
        """Add the column ``a`` to ``N``; its Cholesky factor grows by one row.

        ``N^T N = L L^T`` gives ``[N a]^T [N a] = L' L'^T`` with ``L' = [[L, 0], [w^T, d]]``,
        ``w = L^{-1} N^T a`` (``half``) and ``d^2 = |a|^2 - |w|^2 = |z|^2`` (``zz``).
        """
        s = self.N.shape[1]
        grown = np.zeros((s + 1, s + 1), order="F")
        if s:
            assert self.gram is not None and half is not None
            grown[:s, :s] = self.gram
            grown[s, :s] = half
        grown[s, s] = np.sqrt(zz)
        self.gram = grown
        self.N = np.column_stack((self.N, a)) if s else a[:, None].copy()

    def _bounds(self) -> FloatArray:
        """Signed held bounds ``b`` of the working rows (``a^T v = b``)."""
        rows = np.array(self.work, dtype=np.intp)
        sides = np.array(self.sides, dtype=np.intp)
        return np.where(sides == 0, self.hold[0].take(rows), -self.hold[1].take(rows))

    def _drop(self, index: int) -> None:
        self.free[self.work[index]] = True
        del self.work[index], self.sides[index]
        self.mu = np.delete(self.mu, index)

    def restore_dual_feasibility(self, max_steps: int) -> bool:
        """Start: ``v = c + N mu`` with the warm rows held; drop rows until ``mu >= 0``."""
        while self.steps < max_steps:
            self.steps += 1
            self._columns()
            if not self.work:
                self.v = self.c.copy()
                self.mu = np.zeros(0)
                return True
            if self.gram is None and self.dependent >= 0:  # drop a dependent warm row
                self.free[self.work[self.dependent]] = True
                del self.work[self.dependent], self.sides[self.dependent]
                continue
            mu = self._solve(self._bounds() - self.c.dot(self.N))
            if mu is None:  # cannot happen after a successful factorisation: start cold
                self.free[self.work] = True
                self.work, self.sides = [], []
                continue
            worst = int(np.argmin(mu))
            if mu[worst] >= 0.0:
                self.mu = mu
                self.v = self.c + self.N.dot(mu)
                return True
            # One row at a time (the most negative multiplier): dropping every negative one
            # at once sheds rows that the next solve would have kept.
            self.free[self.work[worst]] = True
            del self.work[worst], self.sides[worst]
        return False

    def most_violated(self, check: tuple[FloatArray, FloatArray]) -> tuple[int, int]:
        """The free row in force most beyond its check bound, and its side (``-1``: none)."""
        uv = self.U.T.dot(self.v)
        with np.errstate(invalid="ignore"):
            below = np.where(self.free, check[0] - uv, 0.0)
            above = np.where(self.free, uv - check[1], 0.0)
        worst = np.maximum(below, above)
        j = int(np.argmax(worst))
        if not worst[j] > 0.0:
            return -1, 0
        return j, 0 if below[j] >= above[j] else 1

    def add(self, row: int, side: int, max_steps: int, steps: int) -> int:
        """Add ``row`` (held at ``side``); returns the step count (``-1``: gave up).

        Partial steps drop working rows whose multiplier reaches zero until the row joins
        (or no longer needs to); ``-1`` on a degenerate step or beyond ``max_steps``.
        """
        a = self.U[:, row] * (1.0 if side == 0 else -1.0)
        b = float(self.hold[0][row] if side == 0 else -self.hold[1][row])
        t_new = 0.0  # multiplier of the row being added
        while steps < max_steps:
            steps += 1
            gap = b - float(a.dot(self.v))  # > 0 while the row is violated (hold bound)
            if gap <= 0.0:
                return steps  # met by partial steps: not added
            if self.work:
                dual = self._solve(self.N.T.dot(a))
                if dual is None:
                    return -1
                half = self._half
                z = a - self.N.dot(dual)
            else:
                dual = np.zeros(0)
                half = None
                z = a
            zz = float(z.dot(z))
            full = gap / zz if zz > _DEPENDENT * float(a.dot(a)) else _INFINITY
            partial = _INFINITY
            blocking = -1
            if dual.size:
                shrinking = dual > 0.0
                if np.count_nonzero(shrinking):
                    ratios = np.where(
                        shrinking, self.mu / np.where(shrinking, dual, 1.0), _INFINITY
                    )
                    blocking = int(np.argmin(ratios))
                    partial = float(ratios[blocking])
            step = min(full, partial)
            if step == _INFINITY:
                return -1  # infeasible direction (cannot happen for a feasible level)
            if full < _INFINITY:
                self.v = self.v + step * z
            self.mu = self.mu - step * dual
            t_new += step
            if step == full:
                self.work.append(row)
                self.sides.append(side)
                self.free[row] = False
                self.mu = np.append(self.mu, t_new)
                self._append(a, half, zz)
                return steps
            self._drop(blocking)
            self._columns()
        return -1
