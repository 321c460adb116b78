r"""Lean closed-form path of one cascade level (few numpy / LAPACK calls per level).

Same problem, same active-set semantics and same KKT conditions as :mod:`.active_set`
(the reference path, still used after a QP and whenever this path gives up), organised
for speed in a control loop:

* the rows in force are never reduced as a whole (no ``C Z``, no shifted bounds): only the
  held rows are, and primal feasibility is checked in ``x`` (``C x`` against bounds that
  were widened once, when the rows were pushed), with ``C x`` kept for the next level;
* a level whose held rows can be met without changing its cost is solved without
  factoring the held rows in the whole space and without multipliers (they are zero):
  :func:`_decoupled` (in the null space of the cost rows) and :func:`_stacked` (cost rows
  and held rows met exactly); held rows that fix all of ``y`` take one LU
  (:func:`_square`); the others the null-space method (:func:`_coupled`);
* products use the ``ndarray.dot`` method (``np.dot`` adds its dispatch to each call);
* LAPACK is called directly on arrays it may overwrite (no defensive copies by f2py), with
  positional arguments (f2py parses keywords slowly; comments name them);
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

_dgeqrf = lapack.dgeqrf
_dorgqr = lapack.dorgqr
_dtrtrs = lapack.dtrtrs
_dgels = lapack.dgels
_dgetrf = lapack.dgetrf
_dgetrs = lapack.dgetrs
_SAFE = 1e6
"""Kept pivots of a rank-deficient ``M`` above ``_SAFE * sv_tol``: see :func:`_lstsq_factored`."""
_K_REGULAR = 1e-2
"""See :func:`_lstsq_factored`."""
_CLEAR = 1e3
"""A triangular factor whose diagonal exceeds ``_CLEAR * sv_tol`` counts as regular (the
ambiguity factor of :class:`.linalg.RowSpace`)."""
_DEGENERATE = 1e-8
"""Held rows whose triangular factor has a diagonal entry below ``_DEGENERATE`` (relative to
``max(1, largest entry)``) are degenerate: left to the reference path."""
_NONE: IndexArray = np.zeros(0, dtype=np.intp)
_NONE.setflags(write=False)


class InForce(NamedTuple):
    """The rows in force of a cascade run, as the lean path sees them.

    Attributes:
        C: Rows, shape ``(k, n)``.
        LU: Their bounds (widened by the fix tolerance), shape ``(k, 2)``: lower, upper.
        lower, upper: The bounds once more widened by :data:`PRIMAL_TOLERANCE` (checks),
            contiguous, shape ``(k,)`` each.
    """

    C: FloatArray
    LU: FloatArray
    lower: FloatArray
    upper: FloatArray


class LevelRows(NamedTuple):
    """A level's inequality rows ``l_I <= A_I x <= u_I`` at ``x0``, with their check bounds.

    The check bounds are those of the reference (:class:`.active_set.LevelData`): each
    bound narrowed and widened by ``PRIMAL_TOLERANCE (1 + |bound|)``. A row not held must
    stay within the widened bounds (``l_chk[0] <= a_i x <= u_chk[1]``); a row held
    violated below must stay below its widened lower bound (``a_i x <= l_chk[1]``), one
    held above above its narrowed upper bound (``a_i x >= u_chk[0]``).

    Attributes:
        A: The rows ``A_I``, shape ``(m, n)``.
        ax0: ``A_I x0``.
        shifted: ``[l_I - A_I x0; u_I - A_I x0]``, shape ``(2, m)``: the bounds of ``A_I Z y``.
        l_chk, u_chk: ``(narrowed, widened)`` lower and upper bounds.
    """

    A: FloatArray
    ax0: FloatArray
    shifted: FloatArray
    l_chk: tuple[FloatArray, FloatArray]
    u_chk: tuple[FloatArray, FloatArray]


class Result(NamedTuple):
    """A level solved in closed form.

    Attributes:
        x: The new ``x``.
        cx: ``C x`` (the rows in force).
        guess: The active set that passed the KKT check.
        ax: ``A_I x`` (the level's inequality rows; None without them).
        lam: Multipliers of the held rows in force, in the order of
            :attr:`ActiveSet.held` (empty when they are zero by construction:
            :func:`_decoupled`, :func:`_stacked`).
    """

    x: FloatArray
    cx: FloatArray
    guess: ActiveSet
    ax: FloatArray | None
    lam: list[float]


def _lstsq(BN: FloatArray, rhs: FloatArray, sv_tol: float, deficient: bool = False) -> FloatArray:
    """Minimum-norm ``argmin_w |BN w - rhs|`` (absolute singular-value cutoff ``sv_tol``).

    One ``dgels`` (QR or LQ, no pivoting) when its triangular factor is clearly regular;
    otherwise the rank-revealing :class:`.linalg.RowSpace` decides, as in the reference.
    ``deficient``: ``BN`` is known to have dependent rows: straight to
    :class:`.linalg.RowSpace`. ``BN`` is kept (copied by f2py).
    """
    if deficient:
        return RowSpace(BN, sv_tol).lstsq(rhs)
    m, n = BN.shape
    if m >= n:
        b = rhs.copy()
    else:
        b = np.zeros(n)
        b[:m] = rhs
    # trans, lwork, overwrite_a (no: BN may be needed by the fallback), overwrite_b
    lqr, w, info = _dgels(BN, b, "N", max(2 * min(m, n), 1), 0, 1)
    if info == 0:
        diag = np.abs(lqr.diagonal()).tolist()
        if min(diag) > max(sv_tol * _CLEAR, 1e-8 * max(diag)):
            return w[:n]
    return RowSpace(BN, sv_tol).lstsq(rhs)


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
    K = N.T.dot(space.Q[:, :p]).T  # (p, c), Fortran order: LAPACK may overwrite it
    b = np.zeros(c)
    b[:p] = space.solve_L(rhs)
    lqr, w, info = _dgels(K, b, "N", 2 * p, 1, 1)  # trans, lwork, overwrite_a, overwrite_b
    if info != 0 or math.prod(np.abs(lqr.diagonal()).tolist()) < _K_REGULAR:
        return None
    return w


def _min_norm(G: FloatArray, h: FloatArray, floor: float = 0.0) -> FloatArray | None:
    """Minimum-norm solution of ``G b = h`` (``G``: ``s x c``, ``s <= c``), one ``dgels``.

    None unless ``G`` has clearly full row rank: the diagonal of its triangular factor above
    ``floor`` and above :data:`_DEGENERATE` relative to ``max(1, largest entry)`` (the test
    of the held rows).
    """
    s, c = G.shape
    if s == 1:  # one row g: b = g h / |g|^2 (its LQ diagonal is |g|)
        g = G[0]
        gg = g.dot(g)
        norm = math.sqrt(gg)
        if norm <= max(floor, _DEGENERATE * max(1.0, norm)):
            return None
        return g * (float(h[0]) / gg)
    b = np.zeros(c)
    b[:s] = h
    # trans, lwork, overwrite_a (no: G is kept), overwrite_b
    lq, w, info = _dgels(G, b, "N", max(2 * s, 1), 0, 1)
    if info != 0:
        return None
    diag = np.abs(lq.diagonal()).tolist()
    if min(diag) <= max(floor, _DEGENERATE * max(1.0, max(diag))):
        return None
    return w


def solve_level(
    rows: InForce,
    cx: FloatArray,
    M: FloatArray | None,
    rhs: FloatArray | None,
    space: RowSpace | None,
    level: LevelRows | None,
    x0: FloatArray,
    Z: FloatArray,
    rotated: FloatArray | None,
    guess: ActiveSet,
    sv_tol: float,
    steps: int,
) -> Result | None:
    """The level's optimum in closed form from ``guess``, corrected up to ``steps`` times.

    ``M``, ``rhs``: equality cost rows in ``y`` (``M = None`` with ``rhs``: the identity
    cost of the final step); ``space``: factorisation of ``M`` (reused when no row binds);
    ``rotated``: ``Z Q`` with ``Q`` the orthogonal factor of ``space`` (None: not formed),
    for :func:`_decoupled` while no level row is held violated; ``cx = C x0``.
    """
    for _ in range(steps + 1):
        outcome = _attempt(rows, cx, M, rhs, space, level, x0, Z, rotated, guess, sv_tol)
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
    rotated: FloatArray | None,
    guess: ActiveSet,
    sv_tol: float,
) -> Result | ActiveSet | None:
    """Solve the level with ``guess`` held and check the KKT conditions.

    Returns the :class:`Result`, a corrected set when the conditions fail, or None when the
    set cannot be solved here.
    """
    held_level = level is not None and bool(guess.below.size or guess.above.size)
    B, t = _cost(M, rhs, level, Z, guess, held_level)
    # M has dependent rows (so has any B containing them).
    deficient = space is not None and M is not None and space.rank < M.shape[0]
    x: FloatArray | None = None
    lam: list[float] = []
    if held_level:
        space = None  # the factorisation of M does not describe B
        assert B is not None
        x = _stacked(rows, cx0, B, t, x0, Z, guess, sv_tol)
    elif rotated is not None and space is not None:
        x = _decoupled(rows, space, t, x0, rotated, guess)
    if x is None:
        solved = _coupled(rows, cx0, B, t, space, deficient, Z, guess, sv_tol)
        if solved is None:
            return None
        y, lam = solved
        x = x0 + Z.dot(y)
    if not math.isfinite(x.dot(x)):
        return None
    return _check(rows, level, guess, x, lam)


def _cost(
    M: FloatArray | None,
    rhs: FloatArray | None,
    level: LevelRows | None,
    Z: FloatArray,
    guess: ActiveSet,
    held_level: bool,
) -> tuple[FloatArray | None, FloatArray]:
    """Cost rows ``B y ~ t``: the equality rows, then the level rows held violated.

    ``B = None``: the identity cost of the final step (``t = rhs``).
    """
    if held_level:
        assert level is not None
        sel = guess.violated
        B = level.A.take(sel, axis=0).dot(Z)
        t = level.shifted[guess.violated_side, sel]
        if M is None or rhs is None:
            return B, t
        return np.concatenate((M, B)), np.concatenate((rhs, t))
    if M is None and level is not None:
        return np.zeros((0, Z.shape[1])), np.zeros(0)
    assert rhs is not None
    return M, rhs


def _decoupled(
    rows: InForce,
    space: RowSpace,
    rhs: FloatArray,
    x0: FloatArray,
    rotated: FloatArray,
    guess: ActiveSet,
) -> FloatArray | None:
    r"""The level's ``x`` when its held rows can be met without changing its cost, else None.

    With ``M = L Q_1^T`` (rank ``p``) and ``Z Q = [Z Q_1, Z Q_0]`` (``rotated``), the cost
    ``|M y - rhs|^2`` depends only on ``a = Q_1^T y``, minimal at ``a = L^+ rhs``. When the
    held rows ``G`` restricted to ``Z Q_0`` (``G_0 = G Z Q_0``, ``s x (r - p)``) have
    clearly full row rank, the minimum-norm ``b`` with ``G_0 b = h - G Z Q_1 a`` meets them
    at an unchanged cost: ``y = Q [a; b]`` is the minimum-norm solution of the held
    equality-constrained least squares (the one :func:`_coupled` computes), and its
    multipliers are zero (the cost gradient vanishes), so no sign check is needed.
    """
    p = space.rank
    held = guess.held
    s = held.size
    if s > rotated.shape[1] - p:
        return None
    x = x0 + rotated[:, :p].dot(space.solve_L(rhs)) if p else x0
    if not s:
        return x
    CS = rows.C.take(held, axis=0)
    N = rotated[:, p:]
    b = _min_norm(CS.dot(N), rows.LU.take(guess.bound_index) - CS.dot(x))
    if b is None:
        return None
    return x + N.dot(b)


def _stacked(
    rows: InForce,
    cx0: FloatArray,
    B: FloatArray,
    t: FloatArray,
    x0: FloatArray,
    Z: FloatArray,
    guess: ActiveSet,
    sv_tol: float,
) -> FloatArray | None:
    """The level's ``x`` when its cost rows and its held rows can all be met exactly.

    Cost rows ``B y ~ t``, held rows ``G y = h`` (None otherwise). When ``[B; G]`` has
    clearly full row rank (one ``dgels``; the tests of :func:`_lstsq` and of the held rows),
    its minimum-norm solution ``y`` meets ``B y = t``: the cost is zero, ``y`` is the
    minimum-norm solution of the held equality-constrained least squares (the one
    :func:`_coupled` computes) and its multipliers are zero.
    """
    held = guess.held
    s = held.size
    if B.shape[0] + s > Z.shape[1]:
        return None
    if s:
        h = rows.LU.take(guess.bound_index)
        h -= cx0.take(held)
        B = np.concatenate((B, rows.C.take(held, axis=0).dot(Z)))
        t = np.concatenate((t, h))
    y = _min_norm(B, t, sv_tol * _CLEAR)
    if y is None:
        return None
    return x0 + Z.dot(y)


def _coupled(
    rows: InForce,
    cx0: FloatArray,
    B: FloatArray | None,
    t: FloatArray,
    space: RowSpace | None,
    deficient: bool,
    Z: FloatArray,
    guess: ActiveSet,
    sv_tol: float,
) -> tuple[FloatArray, list[float]] | None:
    """``y`` and the multipliers of the held rows in force (None: too many or degenerate).

    Null-space method on the held rows, minimum-norm least squares of the cost rows
    ``B y ~ t`` in their complement. ``space``: factorisation of ``B`` (or None);
    ``deficient``: ``B`` has dependent rows.
    """
    r = Z.shape[1]
    identity = B is None
    held = guess.held
    s = held.size
    if not s:
        if B is None:
            return t.copy(), []
        if space is not None:
            return space.lstsq(t), []
        return (RowSpace(B, sv_tol).lstsq(t) if B.shape[0] else np.zeros(r)), []
    if s > r:
        return None
    CS = rows.C.take(held, axis=0)
    GT = CS.dot(Z).T  # Fortran order: LAPACK may overwrite it
    h = rows.LU.take(guess.bound_index)
    h -= cx0.take(held)
    if s == r:
        return _square(GT, h, B, t, identity)
    qr, tau, _, info = _dgeqrf(GT, 3 * s, 1)  # lwork, overwrite_a
    if info != 0:
        return None
    diag = np.abs(qr.diagonal()).tolist()
    if min(diag) <= _DEGENERATE * max(1.0, max(diag)):
        return None  # degenerate held rows: the reference path (and its QP) decides
    full = np.empty((r, r), order="F")
    full[:, :s] = qr
    Q, _, info = _dorgqr(full, tau, 3 * r, 1)  # lwork, overwrite_a
    if info != 0:
        return None
    Q1 = Q[:, :s]
    v, _ = _dtrtrs(qr, h, 0, 1, 0, r, 1)  # lower, trans, unitdiag, lda, overwrite_b
    y = Q1.dot(v)
    N = Q[:, s:]
    if identity:
        y = y + N.dot((t - y).dot(N))
    elif B is not None and B.shape[0]:
        w = None
        if deficient and space is not None:
            w = _lstsq_factored(space, N, t - B.dot(y), sv_tol)
        if w is None:
            w = _lstsq(B.dot(N), t - B.dot(y), sv_tol, deficient)
        y = y + N.dot(w)
    if identity:
        gradient = y - t
    else:
        assert B is not None
        gradient = (B.dot(y) - t).dot(B)
    lam, _ = _dtrtrs(qr, gradient.dot(Q1), 0, 0, 0, r, 1)
    return y, lam.tolist()


def _square(
    GT: FloatArray, h: FloatArray, B: FloatArray | None, t: FloatArray, identity: bool
) -> tuple[FloatArray, list[float]] | None:
    """Held rows ``G`` (square, ``GT = G^T``) that fix all of ``y``.

    ``y = G^{-1} h`` and the multipliers ``G^{-T}`` (cost gradient), through one LU of
    ``G^T``; None when degenerate (the test of the held rows, on the diagonal of ``U``).
    """
    lu, piv, info = _dgetrf(GT, 1)  # overwrite_a
    if info < 0:
        return None
    diag = np.abs(lu.diagonal()).tolist()
    if min(diag) <= _DEGENERATE * max(1.0, max(diag)):
        return None
    y, _ = _dgetrs(lu, piv, h, 1, 1)  # trans, overwrite_b
    if identity:
        gradient = y - t
    else:
        assert B is not None
        gradient = (B.dot(y) - t).dot(B)
    lam, _ = _dgetrs(lu, piv, gradient, 0, 1)
    return y, lam.tolist()


def _check(
    rows: InForce, level: LevelRows | None, guess: ActiveSet, x: FloatArray, lam: list[float]
) -> Result | ActiveSet | None:
    """KKT check of ``x``: the :class:`Result`, or the corrected set to try next.

    ``lam``: multipliers of the held rows in force, in the order of :attr:`ActiveSet.held`.
    """
    below, above = guess.below, guess.above
    held_level = level is not None and bool(below.size or above.size)
    ax = None if level is None else level.A.dot(x)
    if lam or held_level:
        dropped = _drop(level, guess, ax, lam)
        if dropped is not None:
            return dropped
    # Primal feasibility in x: every row in force, every free level row.
    cx = rows.C.dot(x)
    low_force = cx < rows.lower
    high_force = cx > rows.upper
    bad_force = bool(np.count_nonzero(low_force) or np.count_nonzero(high_force))
    bad_level = False
    if level is not None and ax is not None:
        low_level = ax < level.l_chk[0]
        high_level = ax > level.u_chk[1]
        if held_level:  # rows held violated were checked by _drop
            low_level[below] = False
            high_level[above] = False
        bad_level = bool(np.count_nonzero(low_level) or np.count_nonzero(high_level))
    if not (bad_force or bad_level):
        return Result(x, cx, guess, ax, lam)
    add_lower = add_upper = add_below = add_above = _NONE
    if bad_force:
        add_lower = np.flatnonzero(low_force)
        add_upper = np.flatnonzero(high_force)
    if bad_level:
        add_below = np.flatnonzero(low_level)
        add_above = np.flatnonzero(high_level)
    return ActiveSet(
        np.union1d(guess.lower, add_lower),
        np.union1d(guess.upper, add_upper),
        np.union1d(below, add_below),
        np.union1d(above, add_above),
    )


def _drop(
    level: LevelRows | None, guess: ActiveSet, ax: FloatArray | None, lam: list[float]
) -> ActiveSet | None:
    """The set without the rows that hold too much (None: none does).

    Dual feasibility: a held row in force whose multiplier in ``lam`` has the wrong sign; a
    level row held violated (``ax = A_I x``) that is no longer on its side of the bounds.
    """
    below, above = guess.below, guess.above
    drop_lower = drop_upper = drop_below = drop_above = _NONE
    if lam:
        n_lo = guess.lower.size
        tol = DUAL_TOLERANCE * (1.0 + max(map(abs, lam)))
        if min(lam[:n_lo], default=0.0) < -tol:
            drop_lower = guess.lower[np.array(lam[:n_lo]) < -tol]
        if max(lam[n_lo:], default=0.0) > tol:
            drop_upper = guess.upper[np.array(lam[n_lo:]) > tol]
    if level is not None and ax is not None:
        if below.size:
            drop_below = below[ax.take(below) > level.l_chk[1].take(below)]
        if above.size:
            drop_above = above[ax.take(above) < level.u_chk[0].take(above)]
    if not (drop_lower.size or drop_upper.size or drop_below.size or drop_above.size):
        return None
    return ActiveSet(
        np.setdiff1d(guess.lower, drop_lower, assume_unique=True),
        np.setdiff1d(guess.upper, drop_upper, assume_unique=True),
        np.setdiff1d(below, drop_below, assume_unique=True),
        np.setdiff1d(above, drop_above, assume_unique=True),
    )
