r"""Strict-priority hierarchy of least-squares levels, solved as a cascade of small QPs.

Problem. Hard constraints ``H`` (rows ``l <= C x <= u``) and levels ``1..p`` (rows
``lower_k <= A_k x <= upper_k``). With ``v_k(x)`` the per-row violation of level ``k``
(distance of ``A_k x`` to the box ``[lower_k, upper_k]``), the cascade computes

.. math::

    x^* = \arg\min_x |x|^2 \ \text{over}\ S_p,\qquad
    S_k = \arg\min_{x \in S_{k-1}} |v_k(x)|^2,\qquad S_0 = \{x : x \text{ meets } H\},

i.e. level ``k`` is optimised only among the optima of levels ``1..k-1`` (strict priorities,
no weights), then the smallest ``x`` is taken.

Method (MATH.md section 5). The variable is kept as ``x = x0 + Z y`` where the columns of
``Z`` (orthonormal) span the null space of every equality fixed so far. Level ``k``:

* its equality rows ``A_E x = b_E`` enter the cost as ``|A_E Z y - (b_E - A_E x0)|^2``;
* each inequality row gets one free slack ``w_i`` and the row ``l_i <= a_i x - w_i <= u_i``,
  so that ``min w_i^2`` is its squared violation;
* the QP in ``(y, w)`` keeps every hard inequality and every inequality fixed above.

After the solve ``x* = x0 + Z y*``: the optimum of ``A_E x`` and of the violation vector
are unique, so the level is fixed exactly by ``A_E x = A_E x*`` (``Z <- Z null(A_E Z)``
through one SVD with an *absolute* singular-value cutoff) and, for each inequality row,
``min(l_i, a_i x*) - tol <= a_i x <= max(u_i, a_i x*) + tol`` (``tol`` absorbs the round-off
of the level's solve). Closed-form paths avoid the QP when possible: a level without
inequality rows is a least-squares step (accepted when it meets the inequalities in
force); a level already met at ``x0`` is only fixed; the final ``min |x|^2`` step is
``y = -Z^T x0`` when that meets the inequalities.

Robustness. A QP that fails (including ProxSuite's spurious ``PRIMAL_INFEASIBLE`` on
degenerate problems) is retried cold, then solved by a fallback backend; every accepted
``z`` is checked (finite, constraints met to ``check_tolerance``). Infeasible hard
constraints raise :class:`~wbqp.errors.InfeasibleConstraints`; anything else that cannot be
solved raises :class:`~wbqp.errors.SolverFailure`. A returned ``x`` is always finite.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InfeasibleConstraints, InvalidInput, SolverFailure, UnknownBackend
from . import fast
from .active_set import EMPTY, PRIMAL_TOLERANCE, ActiveSet, LevelData, detect, solve_from
from .backends import QPBackend, QPResult, available_backends, default_fallback, make_backend
from .level import Level
from .linalg import RowSpace
from .solution import SOLVED, SOLVED_AFTER_RETRY, SOLVED_BY_FALLBACK, Solution

FloatArray = NDArray[np.float64]
_REFINE_STEPS = 12
"""Least number of active-set corrections tried when refining a QP's solution."""
LevelsArg = Sequence[Level]
ConstraintsArg = Level | Sequence[Level] | None
_QPArrays = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
_BoundsMemo = tuple[tuple[bytes, bytes, float], FloatArray, FloatArray, bool]
"""Raw-bounds key, widened bounds, check bounds, and whether ``x = 0`` meets the rows."""


class HierarchySolver:
    """Stateful lexicographic least-squares solver (one QP object per level, warm-started).

    Keep one instance per control loop: with the ``"proxqp"`` backend each level's
    ProxSuite QP is reused and warm-started while the level's sizes are unchanged.

    Args:
        backend: ``"proxqp"`` (native ProxSuite cascade) or a qpsolvers solver name, see
            :func:`available_backends`.
        regularization: Weight ``w`` of the final step ``min w |x|^2`` over the optimal
            set; ``0`` skips it (then ``x`` is the last level's solution as found).
        fallback: Backend used when the primary one fails twice; ``"auto"`` picks the first
            installed of daqp, clarabel, piqp, quadprog; ``None`` disables it.
        met_tolerance: A level is reported met when its violation norm is below this.
        sv_tolerance: Absolute singular-value cutoff of the least-squares and null-space
            steps (directions with ``sigma <= sv_tolerance`` are treated as rank loss).
        fix_tolerance: Relaxation ``tol`` of inequality rows fixed at their optimal
            violation, relative to ``1 + |a_i x*|``; absorbs the round-off of the QP.
        check_tolerance: Largest violation of a QP's own constraints accepted from a
            backend (relative to ``1 + |bound|``); above it the result counts as a failure.
        warm_start: Keep QP objects between calls (``False`` rebuilds them every solve).
        active_set: Solve levels in closed form on a guessed active set (KKT-checked)
            before using a QP; ``False`` sends every constrained level to the QP backend.
        active_set_steps: Corrections of a guessed active set tried before giving up.
        fast_path: Use the lean closed-form implementation (:mod:`.fast`) first; ``False``
            keeps only the reference one (:mod:`.active_set`). Same results either way.
        **settings: Backend settings (ProxSuite: ``eps_abs``, ``eps_rel``, ``max_iter``, any
            ``qp.settings`` attribute; qpsolvers: the solver's own keys).

    Raises:
        UnknownBackend: if ``backend`` or ``fallback`` is not available.
    """

    def __init__(
        self,
        backend: str = "proxqp",
        *,
        regularization: float = 1.0,
        fallback: str | None = "auto",
        met_tolerance: float = 1e-6,
        sv_tolerance: float = 1e-9,
        fix_tolerance: float = 1e-9,
        check_tolerance: float = 1e-7,
        warm_start: bool = True,
        active_set: bool = True,
        active_set_steps: int = 4,
        fast_path: bool = True,
        **settings: Any,
    ) -> None:
        if not isinstance(backend, str):
            raise UnknownBackend(backend, available_backends())
        self.backend_name = backend
        self._backend: QPBackend = make_backend(backend, settings)
        if fallback == "auto":
            fallback = default_fallback(backend)
        if fallback is not None and fallback == backend:
            fallback = None
        self.fallback_name = fallback
        self._fallback: QPBackend | None = make_backend(fallback) if fallback else None
        if regularization < 0 or not np.isfinite(regularization):
            raise InvalidInput(f"regularization must be finite and >= 0, got {regularization}")
        self.regularization = float(regularization)
        self.met_tolerance = float(met_tolerance)
        self.sv_tolerance = float(sv_tolerance)
        self.fix_tolerance = float(fix_tolerance)
        self.check_tolerance = float(check_tolerance)
        self.warm_start = bool(warm_start)
        self.active_set = bool(active_set)
        self.active_set_steps = int(active_set_steps)
        self.fast_path = bool(fast_path) and self.active_set
        # Widening of the rows in force (relative to 1 + |bound|), and of their check bounds:
        # further by PRIMAL_TOLERANCE (to first order in the tolerances, which are far below
        # the round-off allowance they model).
        self._fix_widening = self.fix_tolerance
        self._fix_steps = np.array([[-1.0], [1.0]]) * self._fix_widening
        self._check_steps = np.array([[-1.0], [1.0]]) * (self.fix_tolerance + PRIMAL_TOLERANCE)
        self._active_sets: dict[int, tuple[tuple[int, ...], ActiveSet]] = {}
        self._eye_cache: dict[int, FloatArray] = {}
        self._buffer_cache: dict[int, tuple[tuple[int, ...], _QPArrays]] = {}
        # Rows in force of a run, reused while the sizes are the same.
        self._run_buffers: _RunBuffers | None = None
        # Widened bounds of the last hard inequality block, keyed by its raw bounds (hard
        # boxes are often the same from one tick to the next).
        self._bounds_memo: _BoundsMemo | None = None

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget all warm-start state (the next solve is cold)."""
        self._backend.reset()
        self._active_sets.clear()
        if self._fallback is not None:
            self._fallback.reset()

    def solve(self, levels: LevelsArg, constraints: ConstraintsArg = None) -> Solution:
        """Solve the hierarchy ``levels`` (highest priority first) under hard ``constraints``.

        Args:
            levels: The prioritised levels; level 0 has the highest priority.
            constraints: Hard rows (a :class:`Level` or a list of them), never violated.

        Returns:
            The :class:`Solution`; ``x`` is finite and meets the hard constraints.

        Raises:
            InvalidInput: if the levels disagree on the number of variables or none is given.
            InfeasibleConstraints: if the hard constraints admit no solution.
            SolverFailure: if a level's QP could not be solved even after retries.
        """
        start = time.perf_counter()
        if not self.warm_start:
            self.reset()
        run = _Run(self, levels, constraints)
        x = run.execute()
        violations, hard = _violations(run.levels, run.constraints, x)
        if run.fallback_used:
            status = SOLVED_BY_FALLBACK
        elif run.retried:
            status = SOLVED_AFTER_RETRY
        else:
            status = SOLVED
        used = [self.backend_name] if run.primary_used or not run.fallback_used else []
        if run.fallback_used and self.fallback_name:
            used.append(self.fallback_name)
        return Solution(
            x=x,
            violations=violations,
            met=violations <= self.met_tolerance,
            constraint_violation=hard,
            status=status,
            iterations=run.iterations,
            solve_time=time.perf_counter() - start,
            backend=self.backend_name,
            backends_used=tuple(used),
            retried=run.retried,
            fallback=run.fallback_used,
            qp_solves=run.qp_solves,
            closed_form_solves=run.closed_form,
            level_names=tuple([lv.name for lv in run.levels]),
            events=tuple(run.events),
        )

    # ------------------------------------------------------------------ helpers
    def _buffers(self, slot: int, r: int, m_slack: int, k: int) -> _QPArrays:
        """Reusable ``H, g, C, l, u`` of a level's QP (allocated when its sizes change).

        The constant blocks are written once: ``H[r:, r:] = I`` and ``C[k:, r:] = -I`` (the
        slack rows), zeros in the off-diagonal blocks.
        """
        key = (slot, r, m_slack, k)
        buffers = self._buffer_cache.get(slot)
        if buffers is None or buffers[0] != key:
            nz = r + m_slack
            H = np.zeros((nz, nz))
            C = np.zeros((k + m_slack, nz))
            if m_slack:
                H[r:, r:] = np.eye(m_slack)
                C[k:, r:] = -np.eye(m_slack)
            arrays = (H, np.zeros(nz), C, np.empty(k + m_slack), np.empty(k + m_slack))
            buffers = (key, arrays)
            self._buffer_cache[slot] = buffers
        return buffers[1]

    def _eye(self, n: int) -> FloatArray:
        eye = self._eye_cache.get(n)
        if eye is None:
            eye = np.eye(n)
            eye.setflags(write=False)
            self._eye_cache[n] = eye
        return eye


def solve(
    levels: LevelsArg,
    constraints: ConstraintsArg = None,
    backend: str = "proxqp",
    **settings: Any,
) -> Solution:
    """Solve a strict hierarchy once (a fresh :class:`HierarchySolver`, no warm start).

    Args:
        levels: Prioritised levels, highest priority first.
        constraints: Hard rows (a :class:`Level` or a list of them).
        backend: See :func:`available_backends`.
        **settings: Keyword arguments of :class:`HierarchySolver` (``regularization``,
            ``met_tolerance``, ...) and backend settings.

    Returns:
        The :class:`Solution`.
    """
    return HierarchySolver(backend, **settings).solve(levels, constraints)


def _violations(
    levels: Sequence[Level], constraints: Sequence[Level], x: FloatArray
) -> tuple[FloatArray, float]:
    """``||v_k(x)||`` of every level and the largest violation of a hard row.

    One stacked product; the largest violation is 0 when every hard row is met.
    """
    rows: list[FloatArray] = []
    lower: list[FloatArray] = []
    upper: list[FloatArray] = []
    starts: list[int] = []
    m = 0
    empty = False  # some level has no rows
    for block in levels:
        rows.append(block.A)
        lower.append(block.lower)
        upper.append(block.upper)
        starts.append(m)
        size = block.A.shape[0]
        empty = empty or not size
        m += size
    for block in constraints:
        rows.append(block.A)
        lower.append(block.lower)
        upper.append(block.upper)
    if not rows:
        return np.zeros(0), 0.0
    ax = np.concatenate(rows).dot(x)
    v = np.concatenate(lower)
    v -= ax
    ax -= np.concatenate(upper)
    np.maximum(v, ax, out=v)
    np.maximum(v, 0.0, out=v)
    hard = max(v[m:].tolist(), default=0.0)
    v = v[:m]
    v *= v
    if not starts:
        return np.zeros(0), hard
    if not empty:
        return np.sqrt(np.add.reduceat(v, starts)), hard
    # An empty level: reduceat would give it the next level's first entry.
    ends = [*starts[1:], m]
    return np.sqrt([float(v[a:b].sum()) for a, b in zip(starts, ends)]), hard


def _level_rows(
    A_I: FloatArray, l_I: FloatArray, u_I: FloatArray, ax0: FloatArray
) -> fast.LevelRows:
    """A level's inequality rows with their check bounds (see :class:`.fast.LevelRows`)."""
    bounds = np.array((l_I, u_I))
    scale = np.minimum(np.abs(bounds), 1e300)
    scale += 1.0
    scale *= PRIMAL_TOLERANCE
    narrow = bounds - scale
    wide = bounds + scale
    return fast.LevelRows(A_I, ax0, bounds - ax0, (narrow[0], wide[0]), (narrow[1], wide[1]))


def _as_level_list(constraints: ConstraintsArg) -> list[Level]:
    if constraints is None:
        return []
    if isinstance(constraints, Level):
        return [constraints]
    result = list(constraints)
    for item in result:
        if not isinstance(item, Level):
            raise InvalidInput(f"constraints must be Level objects, got {type(item).__name__}")
    return result


class _RunBuffers:
    """Arrays of the rows in force of a run, kept by the solver for its next run of the same sizes.

    Attributes:
        C: Rows, shape ``(capacity, n)``.
        LU: Their widened bounds, shape ``(capacity, 2)``: lower, upper per row.
        l, u: The columns of ``LU``.
        chk: The bounds widened once more (checks of the fast path), shape ``(2, capacity)``.
    """

    __slots__ = ("C", "LU", "_views", "chk", "l", "u")

    def __init__(self, capacity: int, n: int) -> None:
        self.C = np.empty((capacity, n))
        self.LU = np.empty((capacity, 2))
        self.l = self.LU[:, 0]
        self.u = self.LU[:, 1]
        self.chk = np.empty((2, capacity))
        self._views: dict[int, fast.InForce] = {}

    def in_force(self, k: int) -> fast.InForce:
        """The first ``k`` rows as :class:`.fast.InForce` (views, made once per ``k``)."""
        views = self._views.get(k)
        if views is None:
            views = fast.InForce(self.C[:k], self.LU[:k], self.chk[0, :k], self.chk[1, :k])
            self._views[k] = views
        return views


class _Run:
    """State of one cascade solve: the inequality rows in force, counters and notes."""

    def __init__(self, solver: HierarchySolver, levels: LevelsArg, constraints: ConstraintsArg):
        levels = list(levels)
        hard = _as_level_list(constraints)
        for item in levels:
            if not isinstance(item, Level):
                raise InvalidInput(f"levels must be Level objects, got {type(item).__name__}")
        every = hard + levels
        if not every:
            raise InvalidInput("solve() needs at least one level or constraint")
        n = every[0].A.shape[1]
        # Inequality rows in force (hard ones, then the fixed ones of solved levels), with
        # their bounds widened by the round-off allowance (what the QPs and checks see).
        capacity = 0
        for item in every:
            if item.A.shape[1] != n:
                raise InvalidInput(
                    f"all levels must have the same number of variables: {every[0]!r} has "
                    f"{n}, {item!r} has {item.n}"
                )
            capacity += item.inequality_rows.size
        self.solver = solver
        self.levels = levels
        self.constraints = hard
        self.n = n
        self.iterations = 0
        self.qp_solves = 0
        self.closed_form = 0
        self.retried = False
        self.fallback_used = False
        self.primary_used = False
        self.events: list[str] = []
        # True once the current x is known to meet every inequality in force (up to the
        # round-off allowance); from then on y = 0 is kept feasible in every QP.
        self.feasible_point_known = False
        # Arrays of the solver's previous run of the same sizes are reused (overwritten).
        buffers = solver._run_buffers
        if buffers is None or buffers.C.shape != (capacity, n):
            buffers = _RunBuffers(capacity, n)
            solver._run_buffers = buffers
        self._buffers = buffers
        self.C = buffers.C
        self.LU = buffers.LU  # per row: lower, upper
        self.l = buffers.l
        self.u = buffers.u
        # The same bounds widened once more by PRIMAL_TOLERANCE (checks of the fast path).
        self.chk = buffers.chk
        self.k = 0
        # C[:k] @ x for the x it was computed at (None: not known).
        self._cx: FloatArray | None = None
        self._cx_for: FloatArray | None = None
        # The starting x = 0 (when no hard equality moves it): A x0 = 0 exactly.
        self._origin: FloatArray | None = None
        # A_I x of the last level with inequality rows solved by the lean path, and that x.
        self._ax: FloatArray | None = None
        self._ax_for: FloatArray | None = None

    # ------------------------------------------------------------------ main loop
    def execute(self) -> FloatArray:
        solver = self.solver
        n = self.n
        x0 = np.zeros(n)
        Z = solver._eye(n)
        # Hard equalities: eliminated once. Hard inequalities: kept in every QP.
        eq_blocks = [
            (c.A[c.equality_rows], c.lower[c.equality_rows])
            for c in self.constraints
            if c.equality_rows.size
        ]
        if eq_blocks:
            A_eq = np.concatenate([A for A, _ in eq_blocks])
            b_eq = np.concatenate([b for _, b in eq_blocks])
            x0, Z = self._lstsq(A_eq, b_eq)
            residual = float(np.max(np.abs(A_eq @ x0 - b_eq)))
            if residual > 1e-7 * (1.0 + float(np.max(np.abs(b_eq)))):
                raise InfeasibleConstraints(
                    f"hard equality constraints are inconsistent (least-squares residual "
                    f"{residual:.3g})"
                )
        origin_feasible = None  # x = 0 meets the hard inequalities (None: not known)
        if len(self.constraints) == 1 and not self.constraints[0].equality_rows.size:
            origin_feasible = self._push_hard(self.constraints[0])
        else:
            for c in self.constraints:
                rows = c.inequality_rows
                if rows.size:
                    self._push(c.A[rows], np.array((c.lower[rows], c.upper[rows])))
        k = self.k
        if eq_blocks:
            self.feasible_point_known = self._meets_inequalities(x0)
        else:  # x0 = 0: C x0 = 0
            if origin_feasible is None:
                origin_feasible = k == 0 or not (
                    np.count_nonzero(self.l[:k] > 0.0) or np.count_nonzero(self.u[:k] < 0.0)
                )
            self.feasible_point_known = origin_feasible
            self._cx, self._cx_for = np.zeros(k), x0
            self._origin = x0

        for index, level in enumerate(self.levels):
            if not level.A.shape[0] or not Z.shape[1]:
                continue
            if level.inequality_rows.size:
                x0, Z = self._inequality_level(index, level, x0, Z)
            else:
                x0, Z = self._equality_level(index, level.A, level.lower, x0, Z)

        if solver.regularization > 0.0 and Z.shape[1] > 0:
            x0 = self._regularize(len(self.levels), x0, Z)
        # Defensive (every accepted step is checked); the dot product is the cheap test.
        if not math.isfinite(x0.dot(x0)) and not np.isfinite(x0).all():
            raise SolverFailure("the cascade produced a non-finite x")
        return x0

    # ------------------------------------------------------------------ levels
    def _equality_level(
        self, index: int, A: FloatArray, b: FloatArray, x0: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Equality rows only: least squares on the level's active set (QP if it fails)."""
        eye = Z is self.solver._eye_cache.get(self.n)  # Z = I (A I == A exactly)
        M = A if eye else A.dot(Z)
        rhs = b if x0 is self._origin else b - A.dot(x0)
        space = RowSpace(M, self.solver.sv_tolerance, null_needed=True)
        p = space.rank
        # Z Q = [Z Q_1, Z Q_0]: the new basis is Z Q_0 (None when the level fixes all of y).
        # Fortran order: column blocks are contiguous.
        rotated = None if p == Z.shape[1] else space.Q if eye else space.rotate(Z)
        if self.k == 0:
            x_new = x0 + Z.dot(space.lstsq(rhs))
        elif self.solver.fast_path:
            x_new = self._fast_level(index, M, rhs, space, None, x0, Z, rotated)
        else:
            x_new = x0 + Z.dot(self._level(index, M, rhs, space, None, None, None, x0, Z))
        self.feasible_point_known = True
        if rotated is None:
            return x_new, np.zeros((self.n, 0))
        return x_new, rotated[:, p:]

    def _inequality_level(
        self, index: int, level: Level, x0: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Rows with inequalities: solved unless already met at ``x0``; then fix the rows."""
        eq_rows, in_rows = level.equality_rows, level.inequality_rows
        mixed = eq_rows.size > 0
        A_I = level.A[in_rows] if mixed else level.A
        l_I = level.lower[in_rows] if mixed else level.lower
        u_I = level.upper[in_rows] if mixed else level.upper
        ax0 = A_I.dot(x0)
        M: FloatArray | None = None
        rhs: FloatArray | None = None
        space: RowSpace | None = None
        met = not (np.count_nonzero(ax0 < l_I) or np.count_nonzero(ax0 > u_I))
        if mixed:
            A_E = level.A[eq_rows]
            M = A_E @ Z
            rhs = level.lower[eq_rows] - A_E @ x0
            space = RowSpace(M, self.solver.sv_tolerance, null_needed=True)
            met = met and bool((np.abs(rhs) <= self.solver.fix_tolerance).all())
        if met:  # l_I <= A_I x0 <= u_I: the level's own bounds are the fixed ones
            x_new = x0
            ax = ax0
            bounds = np.array((l_I, u_I))
        else:
            if self.solver.fast_path:
                rows = _level_rows(A_I, l_I, u_I, ax0)
                x_new = self._fast_level(index, M, rhs, space, rows, x0, Z)
            else:
                y = self._level(index, M, rhs, space, A_I, l_I - ax0, u_I - ax0, x0, Z)
                x_new = x0 + Z @ y
            self.feasible_point_known = True
            kept = self._ax if self._ax_for is x_new else None
            ax = A_I.dot(x_new) if kept is None else kept
            bounds = np.array((np.minimum(l_I, ax), np.maximum(u_I, ax)))
        if space is not None:
            Z = Z @ space.null()
        self._push(A_I, bounds, x_new, ax)
        return x_new, Z

    def _regularize(self, slot: int, x0: FloatArray, Z: FloatArray) -> FloatArray:
        """Final step ``min |x0 + Z y|^2``, i.e. ``min |y + Z^T x0|^2`` (``Z`` orthonormal)."""
        target = -x0.dot(Z)
        if self.k == 0:
            return x0 + Z.dot(target)
        if self.solver.fast_path:
            return self._fast_level(slot, None, target, None, None, x0, Z)
        return x0 + Z @ self._level(slot, None, target, None, None, None, None, x0, Z)

    def _fast_level(
        self,
        slot: int,
        M: FloatArray | None,
        rhs: FloatArray | None,
        space: RowSpace | None,
        rows: fast.LevelRows | None,
        x0: FloatArray,
        Z: FloatArray,
        rotated: FloatArray | None = None,
    ) -> FloatArray:
        """The level's new ``x`` by :func:`.fast.solve_level`, else by :meth:`_level`."""
        solver = self.solver
        k = self.k
        r = Z.shape[1]
        m_I = 0 if rows is None else rows.A.shape[0]
        signature = (r, k, 0 if M is None else M.shape[0], m_I)
        stored = solver._active_sets.get(slot)
        start = stored[1] if stored is not None and stored[0] == signature else EMPTY
        cx = self._cx if self._cx_for is x0 else None
        if cx is None:
            cx = self.C[:k].dot(x0)
        found = fast.solve_level(
            self._buffers.in_force(k),
            cx,
            M,
            rhs,
            space,
            rows,
            x0,
            Z,
            rotated,
            start,
            solver.sv_tolerance,
            solver.active_set_steps,
        )
        if found is not None:
            solver._active_sets[slot] = (signature, found.guess)
            self.closed_form += 1
            self._cx, self._cx_for = found.cx, found.x
            if found.ax is not None:
                self._ax, self._ax_for = found.ax, found.x
            return found.x
        if rows is None:
            y = self._level(slot, M, rhs, space, None, None, None, x0, Z)
        else:
            y = self._level(slot, M, rhs, space, rows.A, rows.shifted[0], rows.shifted[1], x0, Z)
        return x0 + Z @ y

    def _level(
        self,
        slot: int,
        M: FloatArray | None,
        rhs: FloatArray | None,
        space: RowSpace | None,
        A_I: FloatArray | None,
        l_I: FloatArray | None,
        u_I: FloatArray | None,
        x0: FloatArray,
        Z: FloatArray,
    ) -> FloatArray:
        """Solve level ``slot`` in ``y`` (``x = x0 + Z y``); see :mod:`.active_set`.

        ``min 1/2 |M y - rhs|^2 + 1/2 |w|^2`` (``M = None`` with ``rhs``: the identity, the
        final step) subject to the rows in force (``l - C x0 <= C Z y <= u - C x0``) and the
        slack rows ``l_I <= A_I Z y - w <= u_I``. First in closed form on the active set of
        the previous tick (or the empty one), corrected a few times; then by the QP, whose
        solution is refined in closed form on its own active set when the KKT check passes.
        """
        solver = self.solver
        r = Z.shape[1]
        m_I = 0 if A_I is None else A_I.shape[0]
        k = self.k
        H, g, C, l, u = solver._buffers(slot, r, m_I, k)
        Ck = self.C[:k]
        np.matmul(Ck, Z, out=C[:k, :r])
        cx0 = Ck @ x0
        np.subtract(self.l[:k], cx0, out=l[:k])
        np.subtract(self.u[:k], cx0, out=u[:k])
        if self.feasible_point_known:  # keep y = 0 feasible: the QP cannot be infeasible
            np.minimum(l[:k], 0.0, out=l[:k])
            np.maximum(u[:k], 0.0, out=u[:k])
        identity = M is None and rhs is not None
        data = LevelData(C[:k, :r], l[:k], u[:k], M, rhs, identity=identity, row_space=space)
        if A_I is not None and l_I is not None and u_I is not None:
            np.matmul(A_I, Z, out=C[k:, :r])
            l[k:] = l_I
            u[k:] = u_I
            data.set_level_rows(C[k:, :r], l[k:], u[k:])
        signature = (r, k, 0 if M is None else M.shape[0], m_I)
        steps = solver.active_set_steps
        if solver.active_set:
            guess = solver._active_sets.get(slot)
            start = guess[1] if guess is not None and guess[0] == signature else EMPTY
            found = solve_from(data, start, solver.sv_tolerance, steps)
            if found is not None:
                solver._active_sets[slot] = (signature, found[1])
                self.closed_form += 1
                return found[0]
        if M is not None and rhs is not None:
            np.matmul(M.T, M, out=H[:r, :r])
            np.matmul(rhs, M, out=g[:r])
            np.negative(g[:r], out=g[:r])
        elif M is None and rhs is not None:  # identity cost
            np.copyto(H, solver._eye(r))
            np.negative(rhs, out=g[:r])
        else:
            H[:r, :r] = 0.0
            g[:r] = 0.0
        z, _ = self._solve_qp(slot, H, g, C, l, u, x0)
        y = z[:r]
        if solver.active_set:
            # The QP's solution is only accurate to its tolerance: refine it in closed form on
            # its active set, with corrections enough to cross a degenerate vertex (a level
            # with singular cost rows can leave ProxSuite's answer ~1e-6 off the optimum).
            guess_set = detect(data, y)
            budget = max(steps, _REFINE_STEPS, 2 * (k + m_I))
            refined = solve_from(data, guess_set, solver.sv_tolerance, budget)
            if refined is None and solver._fallback is not None:
                # Polish with the fallback (an active-set solver: its vertex is exact).
                polished = solver._fallback.solve(slot, H, g, C, l, u, True, True)
                self.iterations += polished.iterations
                if self._accept(polished, C, l, u):
                    assert polished.z is not None
                    guess_set = detect(data, polished.z[:r])
                    refined = solve_from(data, guess_set, solver.sv_tolerance, budget)
                    self.events.append(
                        f"level {slot}: QP solution polished by {solver._fallback.name}"
                    )
            if refined is not None:
                y, guess_set = refined
            else:
                self.events.append(f"level {slot}: QP solution kept (active-set refinement failed)")
            solver._active_sets[slot] = (signature, guess_set)
        return y

    # ------------------------------------------------------------------ QP with retries
    def _solve_qp(
        self,
        slot: int,
        H: FloatArray,
        g: FloatArray,
        C: FloatArray,
        l: FloatArray,
        u: FloatArray,
        x0: FloatArray,
    ) -> tuple[FloatArray, FloatArray | None]:
        """Primary backend warm, then cold, then the fallback; raise when all fail.

        Returns the accepted ``z`` and the backend's multipliers of ``C`` (None if unknown).
        """
        solver = self.solver
        self.qp_solves += 1
        attempts: list[tuple[str, QPResult]] = []
        feasible = self.feasible_point_known
        for cold in (False, True):
            result = solver._backend.solve(slot, H, g, C, l, u, cold, feasible)
            self.iterations += result.iterations
            label = solver._backend.name + (" cold" if cold else "")
            attempts.append((label, result))
            if self._accept(result, C, l, u):
                self.primary_used = True
                self.feasible_point_known = True
                assert result.z is not None
                return result.z, result.duals
            self.retried = True
            self.events.append(f"level {slot}: {label} failed ({result.status})")
        if solver._fallback is not None:
            result = solver._fallback.solve(slot, H, g, C, l, u, True, feasible)
            self.iterations += result.iterations
            attempts.append((solver._fallback.name, result))
            if self._accept(result, C, l, u):
                self.fallback_used = True
                self.feasible_point_known = True
                self.events.append(f"level {slot}: solved by fallback {solver._fallback.name}")
                assert result.z is not None
                return result.z, result.duals
        summary = "; ".join(f"{name}: {res.status}" for name, res in attempts)
        if not self.feasible_point_known and self._meets_inequalities(x0):
            self.feasible_point_known = True
        if not self.feasible_point_known and any(res.infeasible for _, res in attempts):
            raise InfeasibleConstraints(
                f"the hard constraints admit no solution (found at level {slot}: {summary})"
            )
        raise SolverFailure(f"QP of level {slot} could not be solved ({summary})")

    def _accept(self, result: QPResult, C: FloatArray, l: FloatArray, u: FloatArray) -> bool:
        """A backend's ``z`` is used only if finite and within ``check_tolerance`` of ``[l, u]``."""
        z = result.z
        if not result.ok or z is None or not np.isfinite(z).all():
            return False
        if C.shape[0] == 0:
            return True
        cz = C @ z
        worst = max(float((l - cz).max()), float((cz - u).max()))
        return worst <= self.solver.check_tolerance * (1.0 + float(np.abs(cz).max()))

    # ------------------------------------------------------------------ linear algebra
    def _lstsq(self, M: FloatArray, rhs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Minimum-norm ``argmin |M y - rhs|`` and an orthonormal basis of ``null(M)``.

        Singular values ``<= sv_tolerance`` (absolute) count as zero.
        """
        space = RowSpace(M, self.solver.sv_tolerance, null_needed=True)
        return space.lstsq(rhs), space.null()

    def _push_hard(self, hard: Level) -> bool:
        """Push the rows of the only hard block (all inequalities); True if ``x = 0`` meets them.

        The widened bounds (and that answer) of the solver's previous call are reused when
        the block's bounds are byte-identical (same results): hard boxes rarely change.
        """
        key = (hard.lower.tobytes(), hard.upper.tobytes(), self.solver._fix_widening)
        kept = self.solver._bounds_memo
        k = self.k
        e = k + hard.A.shape[0]
        if kept is not None and kept[0] == key:
            self.C[k:e] = hard.A
            self.LU[k:e] = kept[1]
            self.chk[:, k:e] = kept[2]
            self._cx = self._cx_for = None
            self.k = e
            return kept[3]
        self._push(hard.A, np.array((hard.lower, hard.upper)))
        LU = self.LU[k : self.k]
        origin = not (np.count_nonzero(LU[:, 0] > 0.0) or np.count_nonzero(LU[:, 1] < 0.0))
        if self.k == e:  # no free row dropped: the memo stands for the whole block
            self.solver._bounds_memo = (key, LU.copy(), self.chk[:, k:e].copy(), origin)
        return origin

    def _push(
        self,
        A: FloatArray,
        bounds: FloatArray,
        x: FloatArray | None = None,
        ax: FloatArray | None = None,
    ) -> None:
        """Add rows ``bounds[0] <= A x <= bounds[1]`` (widened by ``fix_tolerance``).

        ``ax = A x`` (optional) extends the kept ``C x`` when it was computed at that ``x``.
        """
        finite = np.isfinite(bounds[0])
        if np.count_nonzero(finite) < finite.size:  # an infinite lower bound
            keep = finite | np.isfinite(bounds[1])
            if not keep.all():
                A, bounds = A[keep], bounds[:, keep]
                ax = None if ax is None else ax[keep]
        k = self.k
        e = k + A.shape[0]
        self.C[k:e] = A
        # lower - tol (1 + |lower|), upper + tol (1 + |upper|), and the check bounds (a further
        # PRIMAL_TOLERANCE (1 + |bound|)); infinite sides stay infinite.
        scale = np.abs(bounds)
        scale += 1.0
        LU = self.LU[k:e].T
        chk = self.chk[:, k:e]
        np.multiply(scale, self.solver._fix_steps, out=LU)
        LU += bounds
        np.multiply(scale, self.solver._check_steps, out=chk)
        chk += bounds
        if self._cx is not None and self._cx_for is x and ax is not None and self._cx.size == k:
            self._cx = np.concatenate((self._cx, ax))
        else:
            self._cx = self._cx_for = None
        self.k = e

    def _meets_inequalities(self, x: FloatArray) -> bool:
        k = self.k
        if k == 0:
            return True
        cx = self.C[:k] @ x
        return bool((cx >= self.l[:k]).all() and (cx <= self.u[:k]).all())
