r"""Lean closed-form path of one cascade level (few numpy / LAPACK calls per level).

Same problem, same active-set semantics and same KKT conditions as :mod:`.active_set`
(the reference path, still used after a QP and whenever this path gives up), organised
for speed in a control loop:

* the rows in force are never reduced as a whole (no ``C Z``, no shifted bounds): only the
  held rows are, and primal feasibility is checked in ``x`` (``C x`` against bounds that
  were widened once, when the rows were pushed), with ``C x`` kept for the next level;
* LAPACK is called directly on arrays it may overwrite (no defensive copies by f2py);
* the multiplier signs are checked on a Python list (a handful of entries).

:func:`solve_level` returns None when it cannot conclude (a degenerate or rank-deficient
set of held rows, or too many corrections): the caller then runs the reference path.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from .active_set import DUAL_TOLERANCE, ActiveSet
from .linalg import RowSpace

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

_dot = np.dot
_dgeqrf = lapack.dgeqrf
_dorgqr = lapack.dorgqr
_dtrtrs = lapack.dtrtrs
_dgels = lapack.dgels
_SAFE = 1e6
"""Kept pivots of a rank-deficient ``M`` above ``_SAFE * sv_tol``: see :func:`_lstsq_factored`."""
_K_REGULAR = 1e-2
"""See :func:`_lstsq_factored`."""
_CLEAR = 1e3
"""A triangular factor whose diagonal exceeds ``_CLEAR * sv_tol`` counts as regular (the
ambiguity factor of :class:`.linalg.RowSpace`)."""
_SIGNS = np.array([[-1.0], [1.0]])
_NONE: IndexArray = np.zeros(0, dtype=np.intp)
_NONE.setflags(write=False)


class InForce(NamedTuple):
    """The rows in force of a cascade run, as the lean path sees them.

    Attributes:
        C: Rows, shape ``(k, n)``.
        LU: Their bounds (widened by the fix tolerance), shape ``(2, k)``: lower, upper.
        chk: The bounds once more widened by :data:`PRIMAL_TOLERANCE` (checks), signed,
            shape ``(2, k)``: ``-lower``, ``upper`` (``C x`` is in bounds when
            ``[-C x; C x] <= chk``).
    """

    C: FloatArray
    LU: FloatArray
    chk: FloatArray


class LevelRows(NamedTuple):
    """A level's inequality rows ``l_I <= A_I x <= u_I`` and their check bounds.

    ``l_chk`` / ``u_chk`` are ``(narrowed, widened)`` pairs of each bound, as in the
    reference (:class:`.active_set.LevelData`).
    """

    A: FloatArray
    l_I: FloatArray
    u_I: FloatArray
    ax0: FloatArray
    l_chk: tuple[FloatArray, FloatArray]
    u_chk: tuple[FloatArray, FloatArray]


class Result(NamedTuple):
    """A level solved in closed form: ``x = x0 + Z y``, ``C x`` and the active set."""

    y: FloatArray
    x: FloatArray
    cx: FloatArray
    guess: ActiveSet


def _lstsq(
    B: FloatArray, N: FloatArray, rhs: FloatArray, sv_tol: float, deficient: bool = False
) -> FloatArray:
    """Minimum-norm ``argmin_w |B N w - rhs|`` (absolute singular-value cutoff ``sv_tol``).

    One ``dgels`` (QR or LQ, no pivoting) when its triangular factor is clearly regular;
    otherwise the rank-revealing :class:`.linalg.RowSpace` decides, as in the reference.
    ``deficient``: ``B`` is known to have dependent rows (so has ``B N``): straight to
    :class:`.linalg.RowSpace`.
    """
    BN = _dot(B, N)
    if deficient:
        return RowSpace(BN, sv_tol).lstsq(rhs)
    m, n = BN.shape
    if m >= n:
        b = rhs.copy()
    else:
        b = np.zeros(n)
        b[:m] = rhs
    lqr, w, info = _dgels(BN, b, overwrite_a=1, overwrite_b=1)
    if info == 0:
        diag = np.abs(lqr.diagonal()).tolist()
        if min(diag) > max(sv_tol * _CLEAR, 1e-8 * max(diag)):
            return w[:n]
    return RowSpace(_dot(B, N), sv_tol).lstsq(rhs)


def _lstsq_factored(
    space: RowSpace, N: FloatArray, rhs: FloatArray, sv_tol: float
) -> FloatArray | None:
    """Minimum-norm ``argmin_w |M N w - rhs|`` for a rank-deficient ``M``, through ``space``.

    ``M = L Q_1^T`` (rank ``p``, :class:`.linalg.RowSpace`): ``w = K^+ L^+ rhs`` with
    ``K = Q_1^T N``, the rows of ``M`` beyond its rank being dropped as in the reference.
    Used only when the product keeps rank ``p`` clearly: the kept pivots of ``M`` exceed
    ``_SAFE * sv_tol`` and ``K`` (singular values ``<= 1``) is far from singular (product of
    the ``|diag|`` of its triangular factor, a lower bound of its smallest singular value,
    at least ``_K_REGULAR``), so the rank decision of the reference (``p``, cutoff
    ``sv_tol`` on ``M N``) is the same. None otherwise.
    """
    p = space.rank
    pivot = space.min_pivot
    c = N.shape[1]
    if p == 0 or p > c or pivot is None or pivot < _SAFE * sv_tol:
        return None
    K = _dot(N.T, space.Q[:, :p]).T  # (p, c), Fortran order: LAPACK may overwrite it
    b = np.zeros(c)
    b[:p] = space.solve_L(rhs)
    lqr, w, info = _dgels(K, b, overwrite_a=1, overwrite_b=1)
    if info != 0 or math.prod(np.abs(lqr.diagonal()).tolist()) < _K_REGULAR:
        return None
    return w


def widen(bound: FloatArray, tol: float) -> FloatArray:
    """``bound + tol (1 + |bound|)`` (infinite bounds stay infinite)."""
    return bound + tol * (1.0 + np.minimum(np.abs(bound), 1e300))


def solve_level(
    rows: InForce,
    cx: FloatArray,
    M: FloatArray | None,
    rhs: FloatArray | None,
    space: RowSpace | None,
    level: LevelRows | None,
    x0: FloatArray,
    Z: FloatArray,
    guess: ActiveSet,
    sv_tol: float,
    steps: int,
) -> Result | None:
    """The level's optimum in closed form from ``guess``, corrected up to ``steps`` times.

    ``M``, ``rhs``: equality cost rows in ``y`` (``M = None`` with ``rhs``: the identity
    cost of the final step); ``space``: factorisation of ``M`` (reused when no row binds);
    ``cx = C x0``.
    """
    for _ in range(steps + 1):
        outcome = _attempt(rows, cx, M, rhs, space, level, x0, Z, guess, sv_tol)
        if isinstance(outcome, Result):
            return outcome
        if outcome is None:
            return None
        guess = outcome
    return None


def _attempt(
    rows: InForce,
    cx0: FloatArray,
    M: FloatArray | None,
    rhs: FloatArray | None,
    space: RowSpace | None,
    level: LevelRows | None,
    x0: FloatArray,
    Z: FloatArray,
    guess: ActiveSet,
    sv_tol: float,
) -> Result | ActiveSet | None:
    r = Z.shape[1]
    identity = M is None
    below, above = guess.below, guess.above
    held_level = level is not None and (below.size or above.size)
    # Cost rows B y ~ t: the equality rows, then the level rows held violated.
    B: FloatArray | None = M
    t = rhs if rhs is not None else np.zeros(0)
    if held_level:
        assert level is not None
        sel = np.concatenate((below, above))
        B = _dot(level.A.take(sel, axis=0), Z)
        shift = level.ax0.take(sel)
        t = np.concatenate((level.l_I.take(below), level.u_I.take(above))) - shift
        if M is not None:
            B = np.concatenate((M, B))
            t = np.concatenate((rhs if rhs is not None else np.zeros(0), t))
        identity = False
    elif level is not None and M is None:
        B = np.zeros((0, r))
        identity = False
    held = guess.held
    s = held.size
    lam_list: list[float] = []
    if s:
        if s > r:
            return None
        CS = rows.C.take(held, axis=0)
        GT = _dot(CS, Z).T  # (r, s), Fortran order: LAPACK may overwrite it
        h = rows.LU[guess.side, held]
        h -= cx0.take(held)
        qr, tau, _, info = _dgeqrf(GT, overwrite_a=1)
        if info != 0:
            return None
        diag = np.abs(qr.diagonal()).tolist()
        if min(diag) <= 1e-8 * max(1.0, max(diag)):
            return None  # degenerate held rows: the reference path (and its QP) decides
        full = np.empty((r, r), order="F")
        full[:, :s] = qr
        Q, _, info = _dorgqr(full, tau, overwrite_a=1)
        if info != 0:
            return None
        Q1 = Q[:, :s]
        v, _ = _dtrtrs(qr, h, trans=1, overwrite_b=1)
        y = _dot(Q1, v)
        if s < r:
            N = Q[:, s:]
            if identity:
                y = y + _dot(N, _dot(t - y, N))
            elif B is not None and B.shape[0]:
                deficient = space is not None and M is not None and space.rank < M.shape[0]
                w = None
                if deficient and not held_level:  # B = M
                    assert space is not None
                    w = _lstsq_factored(space, N, t - _dot(B, y), sv_tol)
                if w is None:
                    w = _lstsq(B, N, t - _dot(B, y), sv_tol, deficient)
                y = y + _dot(N, w)
        if identity:
            gradient = y - t
        else:
            assert B is not None
            gradient = _dot(_dot(B, y) - t, B)
        lam, _ = _dtrtrs(qr, _dot(gradient, Q1), overwrite_b=1)
        lam_list = lam.tolist()
    elif identity:
        y = t.copy()
    elif held_level or space is None:
        assert B is not None
        y = RowSpace(B, sv_tol).lstsq(t) if B.shape[0] else np.zeros(r)
    else:
        y = space.lstsq(t)
    # Dual feasibility: a wrong-sign multiplier means the set holds too much.
    n_lo = guess.lower.size
    drop_lower = drop_upper = drop_below = drop_above = _NONE
    if lam_list:
        tol = DUAL_TOLERANCE * (1.0 + max(map(abs, lam_list)))
        if min(lam_list[:n_lo], default=0.0) < -tol:
            drop_lower = guess.lower[lam[:n_lo] < -tol]
        if max(lam_list[n_lo:], default=0.0) > tol:
            drop_upper = guess.upper[lam[n_lo:] > tol]
    x = x0 + _dot(Z, y)
    if not math.isfinite(_dot(x, x)):
        return None
    ax = None
    if level is not None:
        ax = _dot(level.A, x)
        if below.size:
            drop_below = below[ax.take(below) > level.l_chk[1].take(below)]
        if above.size:
            drop_above = above[ax.take(above) < level.u_chk[0].take(above)]
    if drop_lower.size or drop_upper.size or drop_below.size or drop_above.size:
        return ActiveSet(
            np.setdiff1d(guess.lower, drop_lower, assume_unique=True),
            np.setdiff1d(guess.upper, drop_upper, assume_unique=True),
            np.setdiff1d(below, drop_below, assume_unique=True),
            np.setdiff1d(above, drop_above, assume_unique=True),
        )
    # Primal feasibility in x: every row in force, every free level row.
    cx = _dot(rows.C, x)
    bad_force = bool(cx.size) and np.count_nonzero(np.multiply(_SIGNS, cx) > rows.chk) > 0
    bad_level = False
    if level is not None and ax is not None:
        l_out, u_out = level.l_chk[0], level.u_chk[1]
        if held_level:  # rows held violated were checked above
            l_out, u_out = l_out.copy(), u_out.copy()
            l_out[below] = -np.inf
            u_out[above] = np.inf
        bad_level = np.count_nonzero(ax < l_out) + np.count_nonzero(ax > u_out) > 0
    if not (bad_force or bad_level):
        return Result(y, x, cx, guess)
    add_lower = add_upper = add_below = add_above = _NONE
    if bad_force:
        add_lower = np.flatnonzero(-cx > rows.chk[0])
        add_upper = np.flatnonzero(cx > rows.chk[1])
    if bad_level and ax is not None:
        add_below = np.flatnonzero(ax < l_out)
        add_above = np.flatnonzero(ax > u_out)
    return ActiveSet(
        np.union1d(guess.lower, add_lower),
        np.union1d(guess.upper, add_upper),
        np.union1d(below, add_below),
        np.union1d(above, add_above),
    )
