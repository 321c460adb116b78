r"""Closed-form solution of one cascade level on a guessed active set, with a KKT check.

A level of the cascade (:mod:`.cascade`) is, in the reduced variable ``y``::

    minimise    1/2 |M y - rhs|^2 + 1/2 |w|^2
    subject to  lo <= CZ y <= up                 (the rows in force)
                l_I <= AZ y - w <= u_I           (the level's inequality rows, slack w)

Given an :class:`ActiveSet` -- rows in force held at a bound, and inequality rows of the
level held at their violated bound (``w_i = a_i y - bound_i``; the others have ``w_i = 0``)
-- the level is an equality-constrained least-squares problem. It is solved exactly by the
null-space method (QR of the active rows, minimum-norm least squares in their complement),
then the KKT conditions of the QP above are checked:

* primal: every row in force within its bounds, every level row outside the set within
  its own bounds;
* dual: multipliers of rows held at the lower bound ``>= 0``, at the upper bound ``<= 0``;
  a level row held at its lower bound still violates it (``a_i y <= l_i``), and so on.

When they hold, ``y`` is an exact optimum (no QP tolerance at all). In a control loop the
active set of a level rarely changes between ticks, so the previous tick's set usually
passes; otherwise a few primal/dual updates of the set are tried before the cascade falls
back to its QP backend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from .linalg import RowSpace, orthogonal_complement, solve_upper

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

_NONE: IndexArray = np.zeros(0, dtype=np.intp)
_NONE.setflags(write=False)
_NO_MULTIPLIERS: FloatArray = np.zeros(0)
_NO_MULTIPLIERS.setflags(write=False)

PRIMAL_TOLERANCE = 1e-10
"""Accepted primal violation of a row, relative to ``1 + |bound|``."""
DUAL_TOLERANCE = 1e-9
"""Accepted wrong-sign multiplier, relative to ``1 + max |multiplier|``."""
ACTIVE_TOLERANCE = 1e-8
"""A QP solution's row within this (relative to ``1 + |bound|``) of a bound is active."""


@dataclass(frozen=True)
class ActiveSet:
    """A guess of which rows bind at a level's optimum.

    Attributes:
        lower: Rows in force held at their lower bound (indices into ``CZ``).
        upper: Rows in force held at their upper bound.
        below: Level inequality rows violated below their lower bound (indices into ``AZ``).
        above: Level inequality rows violated above their upper bound.
    """

    lower: IndexArray = field(default_factory=lambda: _NONE)
    upper: IndexArray = field(default_factory=lambda: _NONE)
    below: IndexArray = field(default_factory=lambda: _NONE)
    above: IndexArray = field(default_factory=lambda: _NONE)

    @property
    def size(self) -> int:
        """Number of rows in force held at a bound."""
        return int(self.lower.size + self.upper.size)

    @cached_property
    def held(self) -> IndexArray:
        """``lower`` then ``upper`` (the held rows in force, in the order of the multipliers)."""
        return np.concatenate((self.lower, self.upper))

    @cached_property
    def side(self) -> IndexArray:
        """Per held row: 0 if held at its lower bound, 1 at its upper one."""
        return np.repeat(np.array([0, 1], dtype=np.intp), (self.lower.size, self.upper.size))

    @cached_property
    def bound_index(self) -> IndexArray:
        """Per held row, the position of its held bound in ``(k, 2)`` bounds, flattened.

        ``2 * held + side`` (the bounds array holds a lower, upper pair per row).
        """
        return 2 * self.held + self.side

    @cached_property
    def violated(self) -> IndexArray:
        """``below`` then ``above`` (the level rows held violated, in the order of the cost)."""
        return np.concatenate((self.below, self.above))

    @cached_property
    def violated_side(self) -> IndexArray:
        """Per level row held violated: 0 if below its lower bound, 1 if above its upper one."""
        return np.repeat(np.array([0, 1], dtype=np.intp), (self.below.size, self.above.size))

    @property
    def empty(self) -> bool:
        """Nothing binds and no level row is violated."""
        return not (self.lower.size or self.upper.size or self.below.size or self.above.size)


EMPTY = ActiveSet()


@dataclass
class LevelData:
    """One level's problem in ``y`` (see the module docstring); arrays may be views.

    Attributes:
        CZ, lo, up: Rows in force and their bounds (shifted to ``y``).
        M, rhs: Equality cost rows (``None``: none), or ``rhs`` alone with ``identity``.
        AZ, l_I, u_I: The level's inequality rows (``None``: none).
        identity: The cost is ``1/2 |y - rhs|^2`` (``M`` is the identity; the final step).
        row_space: Factorisation of ``M``, reused when no row binds.
    """

    CZ: FloatArray
    lo: FloatArray
    up: FloatArray
    M: FloatArray | None
    rhs: FloatArray | None
    AZ: FloatArray | None = None
    l_I: FloatArray | None = None
    u_I: FloatArray | None = None
    identity: bool = False
    row_space: RowSpace | None = None

    def __post_init__(self) -> None:
        self.primal_margins()
        self.set_level_rows(self.AZ, self.l_I, self.u_I)

    def primal_margins(self) -> None:
        """Check the rows in force to :data:`PRIMAL_TOLERANCE`, relative to ``1 + |bound|``."""
        self.lo_margin = _widen(self.lo, -PRIMAL_TOLERANCE)
        self.up_margin = _widen(self.up, PRIMAL_TOLERANCE)

    def set_level_rows(
        self, AZ: FloatArray | None, l_I: FloatArray | None, u_I: FloatArray | None
    ) -> None:
        """Set the level's inequality rows (and their check bounds)."""
        self.AZ, self.l_I, self.u_I = AZ, l_I, u_I
        if AZ is None or l_I is None or u_I is None:
            self.l_I_margin = self.u_I_margin = (np.zeros(0), np.zeros(0))
            return
        # Lower bounds (widened, narrowed) and upper bounds (narrowed, widened): a free row
        # must stay inside the widened bounds, a row held violated on the violated side of
        # the narrowed one.
        self.l_I_margin = (_widen(l_I, -PRIMAL_TOLERANCE), _widen(l_I, PRIMAL_TOLERANCE))
        self.u_I_margin = (_widen(u_I, -PRIMAL_TOLERANCE), _widen(u_I, PRIMAL_TOLERANCE))

    @property
    def r(self) -> int:
        """Number of reduced variables."""
        return int(self.CZ.shape[1])


@dataclass
class Attempt:
    """Outcome of :func:`attempt`.

    Attributes:
        y: The optimum when the KKT conditions hold, else None.
        next_guess: A corrected active set to try next (None: give up, e.g. degenerate).
        lam: Multipliers of the held rows in force (order of :attr:`ActiveSet.held`) of
            the optimum ``y`` (empty otherwise).
    """

    y: FloatArray | None
    next_guess: ActiveSet | None
    lam: FloatArray = field(default_factory=lambda: _NO_MULTIPLIERS)


def attempt(data: LevelData, guess: ActiveSet, sv_tol: float) -> Attempt:
    """Solve ``data`` with ``guess`` held active and check the KKT conditions."""
    B, t = _cost(data, guess)
    G = data.CZ[np.concatenate([guess.lower, guess.upper])] if guess.size else None
    h = (
        np.concatenate([data.lo[guess.lower], data.up[guess.upper]])
        if G is not None
        else np.zeros(0)
    )
    reuse = data.row_space if guess.below.size == 0 and guess.above.size == 0 else None
    solved = constrained_lstsq(B, t, G, h, sv_tol, data.r, reuse)
    if solved is None:
        return Attempt(None, None)
    y, lam = solved
    if not np.isfinite(y).all():
        return Attempt(None, None)
    return _check(data, guess, y, lam)


def solve_from(
    data: LevelData, guess: ActiveSet, sv_tol: float, steps: int
) -> tuple[FloatArray, ActiveSet, FloatArray] | None:
    """:func:`attempt` from ``guess``, correcting the set up to ``steps`` times.

    Returns the optimum ``y``, its active set and the multipliers of its held rows in force
    (order of :attr:`ActiveSet.held`), or None.
    """
    for _ in range(steps + 1):
        outcome = attempt(data, guess, sv_tol)
        if outcome.y is not None:
            return outcome.y, guess, outcome.lam
        if outcome.next_guess is None:
            return None
        guess = outcome.next_guess
    return None


def detect(data: LevelData, y: FloatArray) -> ActiveSet:
    """The active set of a (QP) solution ``y``, reduced to rows that carry a multiplier.

    The level rows violated at ``y`` are held; among the rows in force near a bound, a
    non-negative least-squares fit of the cost gradient picks a linearly independent subset
    with multipliers of the right sign (a degenerate vertex has more near-active rows than
    variables; holding all of them would make the closed form impossible).
    """
    return detect_with_multipliers(data, y)[0]


def detect_with_multipliers(data: LevelData, y: FloatArray) -> tuple[ActiveSet, FloatArray]:
    """:func:`detect`, and the multipliers of its held rows in force.

    The multipliers are the non-negative least-squares weights of the fit, signed as those
    of the closed forms (order of :attr:`ActiveSet.held`: rows at their lower bound ``>=
    0``, at their upper bound ``<= 0``), so that the cost gradient is ``sum_i lam_i c_i``
    (``c_i`` the rows of ``CZ``) up to the fit's residual.
    """
    below = above = _NONE
    if data.AZ is not None and data.l_I is not None and data.u_I is not None:
        az = data.AZ @ y
        below = np.flatnonzero(az < _widen(data.l_I, -ACTIVE_TOLERANCE))
        above = np.flatnonzero(az > _widen(data.u_I, ACTIVE_TOLERANCE))
    k = data.CZ.shape[0]
    if not k:
        return ActiveSet(below=below, above=above), _NO_MULTIPLIERS
    cz = data.CZ @ y
    near_lo = np.flatnonzero(cz <= _widen(data.lo, ACTIVE_TOLERANCE))
    near_up = np.flatnonzero(cz >= _widen(data.up, -ACTIVE_TOLERANCE))
    if not (near_lo.size or near_up.size):
        return ActiveSet(below=below, above=above), _NO_MULTIPLIERS
    B, t = _cost(data, ActiveSet(below=below, above=above))
    gradient = y - t if B is None else B.T @ (B @ y - t)
    columns = np.concatenate([data.CZ[near_lo], -data.CZ[near_up]]).T
    from scipy.optimize import nnls  # loaded by HierarchySolver (not by importing wbqp)

    weights, _ = nnls(columns, gradient)
    strong = weights > 1e-12 * (1.0 + float(weights.max(initial=0.0)))
    n_lo = near_lo.size
    lam = np.concatenate((weights[:n_lo][strong[:n_lo]], -weights[n_lo:][strong[n_lo:]]))
    return ActiveSet(near_lo[strong[:n_lo]], near_up[strong[n_lo:]], below, above), lam


def constrained_lstsq(
    B: FloatArray | None,
    t: FloatArray,
    G: FloatArray | None,
    h: FloatArray,
    sv_tol: float,
    r: int,
    row_space: RowSpace | None = None,
) -> tuple[FloatArray, FloatArray] | None:
    """Minimum-norm ``argmin |B y - t|^2`` subject to ``G y = h``, and the multipliers.

    ``B = None`` is the identity. The multipliers ``lam`` satisfy ``B^T (B y - t) = G^T lam``.
    ``row_space`` (a factorisation of ``B``) is reused when there is no ``G``. Returns None
    when ``G`` is not of clearly full row rank.
    """
    if G is None or G.shape[0] == 0:
        if B is None:
            return t.copy(), np.zeros(0)
        space = row_space if row_space is not None else RowSpace(B, sv_tol)
        return space.lstsq(t), np.zeros(0)
    split = orthogonal_complement(G)
    if split is None:
        return None
    Q1, R, N = split
    y = Q1 @ solve_upper(R, h, transpose=True)
    if N.shape[1]:
        if B is None:
            y = y + N @ (N.T @ (t - y))
        elif B.shape[0]:
            y = y + N @ RowSpace(B @ N, sv_tol).lstsq(t - B @ y)
    gradient = y - t if B is None else B.T @ (B @ y - t)
    lam = solve_upper(R, Q1.T @ gradient)
    return y, lam


# ---------------------------------------------------------------------- helpers
def _widen(bound: FloatArray, tol: float) -> FloatArray:
    """``bound + tol (1 + |bound|)`` (infinite bounds stay infinite)."""
    return bound + tol * (1.0 + np.minimum(np.abs(bound), 1e300))


def _cost(data: LevelData, guess: ActiveSet) -> tuple[FloatArray | None, FloatArray]:
    """Stacked cost rows ``B y ~ t``: equality rows, then the violated level rows."""
    rhs = data.rhs if data.rhs is not None else np.zeros(0)
    if data.identity:
        return None, rhs
    held = guess.below.size + guess.above.size
    if not held or data.AZ is None or data.l_I is None or data.u_I is None:
        M = data.M if data.M is not None else np.zeros((0, data.r))
        return M, rhs
    rows = [data.AZ[guess.below], data.AZ[guess.above]]
    targets = [data.l_I[guess.below], data.u_I[guess.above]]
    if data.M is not None:
        rows.insert(0, data.M)
        targets.insert(0, rhs)
    return np.concatenate(rows), np.concatenate(targets)


def _outside(values: FloatArray, lower: FloatArray, upper: FloatArray) -> bool:
    """Any entry of ``values`` below ``lower`` or above ``upper``."""
    return bool(values.size) and float(np.maximum(lower - values, values - upper).max()) > 0.0


def _check(data: LevelData, guess: ActiveSet, y: FloatArray, lam: FloatArray) -> Attempt:
    """KKT check of ``y`` (see the module docstring); on failure, propose a corrected set."""
    # Dual feasibility first: a wrong-sign multiplier means the set holds too much.
    drop_lower = drop_upper = drop_below = drop_above = _NONE
    if lam.size:
        values = lam.tolist()
        tol = DUAL_TOLERANCE * (1.0 + max(abs(v) for v in values))
        n_lo = guess.lower.size
        if min(values[:n_lo], default=0.0) < -tol:
            drop_lower = guess.lower[lam[:n_lo] < -tol]
        if max(values[n_lo:], default=0.0) > tol:
            drop_upper = guess.upper[lam[n_lo:] > tol]
    az = None
    if data.AZ is not None:
        az = data.AZ @ y
        if guess.below.size:
            rows = guess.below
            drop_below = rows[az[rows] > data.l_I_margin[1][rows]]
        if guess.above.size:
            rows = guess.above
            drop_above = rows[az[rows] < data.u_I_margin[0][rows]]
    if drop_lower.size or drop_upper.size or drop_below.size or drop_above.size:
        return Attempt(
            None,
            ActiveSet(
                np.setdiff1d(guess.lower, drop_lower, assume_unique=True),
                np.setdiff1d(guess.upper, drop_upper, assume_unique=True),
                np.setdiff1d(guess.below, drop_below, assume_unique=True),
                np.setdiff1d(guess.above, drop_above, assume_unique=True),
            ),
        )
    # Primal feasibility: add the violated rows.
    cz = data.CZ @ y if data.CZ.shape[0] else None
    bad_force = cz is not None and _outside(cz, data.lo_margin, data.up_margin)
    bad_level = False
    if az is not None:
        held = guess.below.size or guess.above.size
        l_out, u_out = data.l_I_margin[0], data.u_I_margin[1]
        if held:  # rows held violated were checked above
            l_out, u_out = l_out.copy(), u_out.copy()
            l_out[guess.below] = -np.inf
            u_out[guess.above] = np.inf
        bad_level = _outside(az, l_out, u_out)
    if not (bad_force or bad_level):
        return Attempt(y, None, lam)
    add_lower = add_upper = add_below = add_above = _NONE
    if bad_force and cz is not None:
        add_lower = np.flatnonzero(cz < data.lo_margin)
        add_upper = np.flatnonzero(cz > data.up_margin)
    if bad_level and az is not None:
        add_below = np.flatnonzero(az < l_out)
        add_above = np.flatnonzero(az > u_out)
    return Attempt(
        None,
        ActiveSet(
            np.union1d(guess.lower, add_lower),
            np.union1d(guess.upper, add_upper),
            np.union1d(guess.below, add_below),
            np.union1d(guess.above, add_above),
        ),
    )
