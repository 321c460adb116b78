r"""Strict-priority hierarchy of least-squares levels, solved as a cascade of small QPs.

Problem. Hard constraints ``H`` (rows ``l <= C x <= u``) and levels ``1..p`` (rows
``lower_k <= A_k x <= upper_k``). With ``v_k(x)`` the per-row violation of level ``k``
(distance of ``A_k x`` to the box ``[lower_k, upper_k]``), the cascade computes

.. math::

    x^* = \arg\min_x |x|^2 \ \text{over}\ S_p,\qquad
    S_k = \arg\min_{x \in S_{k-1}} |v_k(x)|^2,\qquad S_0 = \{x : x \text{ meets } H\},

i.e. level ``k`` is optimised only among the optima of levels ``1..k-1`` (strict priorities,
no weights), then the smallest ``x`` is taken.

Method (docs/math.md, "The strict hierarchy of QPs"). The variable is kept as ``x = x0 + Z y`` where
the columns of ``Z`` (orthonormal) span the null space of every equality fixed so far. Level ``k``:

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
``y = -Z^T x0`` when that meets the inequalities. A level's rows that bind with a positive
multiplier at its optimum (rows in force, and its own rows held violated) are implicit
equalities of its optimal set: they are fixed with the level (``Z <- Z null(G Z)``), so
that later levels keep a feasible set with an interior (``_Run._fix_binding``).

Bounded guessing. Each level first tries the active set of its last solve; when it fails
(the set moves: a saturated level chattering between limits), a level without inequality
rows of its own runs a bounded, warm-started dual active-set search (:mod:`.search`) and
is solved in closed form on the set found. The QP comes only after.

Compiled path. When numba is installed (``compiled=None`` or ``True``), the whole lean path
of a tick runs in one compiled kernel (:func:`.kernels.cascade_kernel`: every level's
factorisations, closed forms, KKT checks, null-space and binding-row updates, the search,
the final step, the violations), the same algorithm as this module's Python path
(``compiled=False``, the reference) with its own factorisation loops: results agree to
round-off. When a level needs its QP, the kernel stops before it and the Python path goes
on from there with the kernel's state and stored sets (:class:`.compiled.SetMemory`). A
level in conflict that takes a hundred search steps costs microseconds, not ticks.

Reproducibility. A level's solution comes from a closed form on an active set (LAPACK
through scipy, a fixed sequence of calls), so the same inputs give the same bits in every
process. ProxSuite's iterates do not (they depend on the heap addresses of its buffers): a
QP's solution only proposes an active set and the closed form on it is kept; only when that
refinement fails is a QP's own answer passed on (the fallback's, deterministic, if it has
one), and the event says so.

Robustness. A QP that fails (including ProxSuite's spurious ``PRIMAL_INFEASIBLE`` on
degenerate problems) is retried cold, then solved by a fallback backend; every accepted
``z`` is checked (finite, constraints met to ``check_tolerance``). Infeasible hard
constraints raise :class:`~wbqp.errors.InfeasibleConstraints`; anything else that cannot be
solved raises :class:`~wbqp.errors.SolverFailure`. A returned ``x`` is always finite.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from .._numba_cache import compiled_by_default
from ..errors import InfeasibleConstraints, InvalidInput, SolverFailure, UnknownBackend
from . import fast
from .active_set import (
    EMPTY,
    PRIMAL_TOLERANCE,
    ActiveSet,
    LevelData,
    detect,
    detect_with_multipliers,
    solve_from,
)
from .backends import QPBackend, QPResult, available_backends, default_fallback, make_backend
from .level import Level
from .linalg import RowSpace
from .options import SOLVER_OPTIONS, backend_settings
from .search import find_active_set
from .solution import SOLVED, SOLVED_AFTER_RETRY, SOLVED_BY_FALLBACK, Solution

FloatArray = NDArray[np.float64]
_dpstrf = lapack.dpstrf
_dpotrs = lapack.dpotrs
_REFINE_STEPS = 12
"""Corrections of the active set detected at a QP's solution tried when refining it (then
the fallback polishes it, and its solution is refined once more)."""
_NO_ROWS: NDArray[np.intp] = np.zeros(0, dtype=np.intp)
_NO_ROWS.setflags(write=False)
_NO_VALUES: FloatArray = np.zeros(0)
_NO_VALUES.setflags(write=False)
CONSTANT_ROW = 1e-8
"""A row in force whose component in the remaining basis is below this fraction of its norm
is dropped (see ``_Run._drop_constant_rows``); the closed forms' degeneracy test of held rows
uses the same scale."""
BINDING_TOLERANCE = 1e-6
"""A row in force (or a level row held violated) is fixed as an equality for the later
levels when its multiplier (its violation) exceeds this, relative to ``1 + the largest``
of the level (see ``_Run._fix_binding``)."""
HARD_TOLERANCE = 1e-12
"""A hard row not held by a closed form may miss its bound by at most this, relative to
``1 + |bound|`` (its check bounds); held, it sits at the bound itself (round-off)."""
COMPLEMENTARITY = 1e-6
"""Relative tolerance of the complementarity check of a QP's multipliers (QP only, see
``_complementary``)."""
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
            violation, relative to ``1 + |a_i x*|``; absorbs the round-off of the QP. The
            hard rows are never relaxed: held at their own bounds, checked to
            :data:`HARD_TOLERANCE`.
        check_tolerance: Largest violation of a QP's own constraints accepted from a
            backend (relative to ``1 + |bound|``); above it the result counts as a failure.
        warm_start: Keep QP objects between calls (``False`` rebuilds them every solve).
        active_set: Solve levels in closed form on a guessed active set (KKT-checked)
            before using a QP: the sets of the last solves, then (levels without inequality
            rows of their own) the set found by a bounded active-set search; ``False``
            sends every constrained level to the QP backend (QP only: the rows that bind at
            each QP's optimum, detected with their multipliers, are still fixed for the
            later levels).
        active_set_steps: Corrections of a stored active set tried before the search.
        fast_path: Use the lean closed-form implementation (:mod:`.fast`) first; ``False``
            keeps only the reference one (:mod:`.active_set`). Same results either way.
        compiled: Run the cascade in compiled kernels (:mod:`.compiled`, numba): with
            ``fast_path``, a tick's whole lean path in one kernel call (the Python path goes
            on from a level that needs a QP); otherwise the active-set search. ``None``
            (default): when numba is installed, unless the environment variable
            ``WBQP_COMPILED`` is ``0``; ``False``: the pure-Python reference; ``True``:
            required (raises :class:`~wbqp.errors.InvalidInput` without numba). The same
            decisions (sets, closed forms, QPs) and the same ``x`` to round-off (the
            kernels factorise with their own loops, not LAPACK: not bit for bit; each path
            is reproducible on its own).
        **settings: Backend settings (ProxSuite: ``eps_abs``, ``eps_rel``, ``max_iter``, any
            ``qp.settings`` attribute; qpsolvers: the solver's own keys).

    Raises:
        UnknownBackend: if ``backend`` or ``fallback`` is not available.
        InvalidInput: for an option that is neither the solver's nor a setting of the
            backend (listing both, :mod:`wbqp.hierarchy.options`), or an option value out of
            range (a negative tolerance, a non-boolean switch).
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
        compiled: bool | None = None,
        **settings: Any,
    ) -> None:
        if not isinstance(backend, str):
            raise UnknownBackend(backend, available_backends())
        _check_options(backend, settings)
        given = {
            "met_tolerance": met_tolerance,
            "sv_tolerance": sv_tolerance,
            "fix_tolerance": fix_tolerance,
            "check_tolerance": check_tolerance,
            "warm_start": warm_start,
            "active_set": active_set,
            "active_set_steps": active_set_steps,
            "fast_path": fast_path,
        }
        if compiled is not None:
            given["compiled"] = compiled
        for name, value in given.items():
            SOLVER_OPTIONS[name].check(name, value)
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
        self.compiled, self._find_active_set = _search_function(compiled)
        # scipy.optimize (its nnls finds the binding rows after a QP, active_set.detect):
        # imported with the solver, about 0.2 s once per process, so that no solve pays it
        import scipy.optimize  # noqa: F401

        # The compiled cascade (the whole lean path of a tick in one kernel call) and the
        # stored active sets it keeps (handed to the dicts below when a level goes on in
        # Python).
        self._memory: Any = None
        self._kernel: Any = None
        if self.compiled and self.fast_path:
            from .compiled import SetMemory, run_kernel
            from .kernels import DONE, NOT_STARTED

            self._memory = SetMemory()
            self._kernel = (run_kernel, DONE, NOT_STARTED)
        self._wide = self.fix_tolerance + PRIMAL_TOLERANCE
        # Widening of the rows in force (relative to 1 + |bound|), and of their check bounds:
        # further by PRIMAL_TOLERANCE (to first order in the tolerances, which are far below
        # the round-off allowance they model).
        self._fix_widening = self.fix_tolerance
        self._fix_steps = np.array([[-1.0], [1.0]]) * self._fix_widening
        self._check_steps = np.array([[-1.0], [1.0]]) * (self.fix_tolerance + PRIMAL_TOLERANCE)
        # The hard rows are held at their own bounds (no widening) and checked to
        # HARD_TOLERANCE (see the constant).
        self._hard_check_steps = np.array([[-1.0], [1.0]]) * HARD_TOLERANCE
        self._active_sets: dict[int, tuple[tuple[int, ...], ActiveSet]] = {}
        # Per slot: its last solve needed the search or the QP (its active set is moving:
        # the next solve goes straight to the search, see _Run._fast_level).
        self._unsettled: dict[int, bool] = {}
        # Per slot: the set its stored set replaced (a start for the search).
        self._older_sets: dict[int, tuple[tuple[int, ...], ActiveSet]] = {}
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
        self._unsettled.clear()
        self._older_sets.clear()
        if self._memory is not None:
            self._memory.clear()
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
        if self._memory is not None:
            return self._solve_compiled(levels, constraints, start)
        run = _Run(self, levels, constraints)
        x = run.execute()
        return self._solution(run, x, start)

    def _solution(self, run: _Run, x: FloatArray, start: float) -> Solution:
        """The :class:`Solution` of a run of the Python path."""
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

    def _solve_compiled(
        self, levels: LevelsArg, constraints: ConstraintsArg, start: float
    ) -> Solution:
        """:meth:`solve` through the compiled cascade (:func:`.kernels.cascade_kernel`).

        The kernel runs the lean path of every level; when a level's closed forms fail (its
        QP decides) it stops before that level and the cascade goes on in Python from
        there, with the kernel's state (``x``, ``Z``, the rows in force) and its stored
        active sets.
        """
        run_kernel, DONE, NOT_STARTED = self._kernel
        level_list, hard, n, capacity = _checked(levels, constraints)
        memory = self._memory
        hard_equalities = any(c.equality_rows.size for c in hard)
        if hard_equalities or n == 0:  # the Python path eliminates hard equalities
            return self._solve_python_from(level_list, hard, 0, None, start)
        p = len(level_list)
        sizes = [lv.A.shape[0] for lv in level_list]
        starts = np.array([0, *itertools.accumulate(sizes)], dtype=np.int64)
        # The levels' rows and the hard rows, each stacked (writable, C-contiguous float64:
        # one signature, one compilation): read in the stack TaskStack built, or copied.
        rows = stacked_rows(level_list, hard)
        if rows is None:
            blocks = hard + level_list
            A_all = np.concatenate([b.A for b in blocks])
            lower_all = np.concatenate([b.lower for b in blocks])
            upper_all = np.concatenate([b.upper for b in blocks])
            m_hard = A_all.shape[0] - int(starts[-1])
            HA, hl, hu = A_all[:m_hard], lower_all[:m_hard], upper_all[:m_hard]
            A, lower, upper = A_all[m_hard:], lower_all[m_hard:], upper_all[m_hard:]
        else:
            A, lower, upper, HA, hl, hu = rows
        memory.ensure(p + 1, 4 + 2 * (capacity + max(sizes, default=0)))
        buffers = self._run_buffers
        if buffers is None or buffers.C.shape != (capacity, n):
            buffers = _RunBuffers(capacity, n)
            self._run_buffers = buffers
        result = run_kernel(
            A, lower, upper, starts, HA, hl, hu, buffers.C, buffers.LU, buffers.chk, memory,
            self.sv_tolerance, self._fix_widening, self._wide, self.active_set_steps,
            self.regularization > 0.0,
        )  # fmt: skip
        if result.status == NOT_STARTED:
            return self._solve_python_from(level_list, hard, 0, None, start)
        if result.status != DONE:
            return self._solve_python_from(level_list, hard, result.level, result, start)
        violations = result.violations
        return Solution(
            x=result.x,
            violations=violations,
            met=violations <= self.met_tolerance,
            constraint_violation=result.hard,
            status=SOLVED,
            iterations=0,
            solve_time=time.perf_counter() - start,
            backend=self.backend_name,
            backends_used=(self.backend_name,),
            retried=False,
            fallback=False,
            qp_solves=0,
            closed_form_solves=result.closed_form,
            level_names=tuple([lv.name for lv in level_list]),
            events=(),
        )

    def _solve_python_from(
        self, levels: list[Level], hard: list[Level], first: int, state: Any, start: float
    ) -> Solution:
        """The Python cascade from level ``first`` (``state``: the kernel's, None: from the start).

        The stored sets of the slots from ``first`` on are handed to the Python path and
        taken back after it (also when it raises).
        """
        memory = self._memory
        memory.load(self, first)
        try:
            run = _Run(self, levels, hard)
            x = run.execute(first, state)
        finally:
            memory.save(self, first)
        return self._solution(run, x, start)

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

    Raises:
        InvalidInput: for an unknown option (listing the known ones), besides the errors
            of :meth:`HierarchySolver.solve`.
    """
    return HierarchySolver(backend, **settings).solve(levels, constraints)


_SearchFunction = Callable[..., ActiveSet | None]


def _search_function(compiled: bool | None) -> tuple[bool, _SearchFunction]:
    """Whether the compiled path is on, and the active-set search it uses.

    The compiled module (and numba) is imported only when the path is on.
    """
    if compiled is None:
        compiled = compiled_by_default()
    if not compiled:
        return False, find_active_set
    from . import compiled as kernels

    if not kernels.AVAILABLE:
        raise InvalidInput("HierarchySolver(compiled=True) needs numba (pip install numba)")
    kernels.warm_up()
    return True, kernels.find_active_set


def _check_options(backend: str, settings: dict[str, Any]) -> None:
    """Refuse a setting that is neither a solver option nor one of ``backend``'s settings."""
    known = backend_settings(backend)
    if known is None:  # a backend that does not list its settings (or an unknown one)
        return
    unknown = [name for name in settings if name not in known]
    if unknown:
        names = ", ".join(repr(name) for name in unknown)
        raise InvalidInput(
            f"HierarchySolver(backend={backend!r}): unknown option{'s' if len(unknown) > 1 else ''}"
            f" {names} (solver options: backend, {', '.join(SOLVER_OPTIONS)}; {backend} "
            f"settings: {', '.join(known)})"
        )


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


def _stored_set(
    store: dict[int, tuple[tuple[int, ...], ActiveSet]], slot: int, signature: tuple[int, ...]
) -> ActiveSet | None:
    """The set stored for ``slot`` if it was found for the same sizes (None otherwise)."""
    stored = store.get(slot)
    return stored[1] if stored is not None and stored[0] == signature else None


def _same_set(a: ActiveSet, b: ActiveSet) -> bool:
    """Whether two active sets hold the same rows on the same sides."""
    pairs = ((a.lower, b.lower), (a.upper, b.upper), (a.below, b.below), (a.above, b.above))
    return all(p.size == q.size for p, q in pairs) and all(
        p.tobytes() == q.tobytes() for p, q in pairs
    )


def _complementary(duals: FloatArray, cz: FloatArray, l: FloatArray, u: FloatArray) -> bool:
    """Whether a QP's multipliers sit only on rows at the matching bound.

    ProxSuite's convention (``H z + g + C^T y = 0``): ``y_i < 0`` at a lower bound, ``y_i >
    0`` at an upper one. A multiplier above :data:`COMPLEMENTARITY` ``(1 + max |y|)`` on a row
    farther than ``COMPLEMENTARITY (1 + |bound|)`` from that bound fails: warm-started,
    ProxSuite 0.8 reports SOLVED for such points (small primal and dual residuals, a
    multiplier on an inactive row), 1e-5 above the level's optimum on the planar exchange.
    """
    tol = COMPLEMENTARITY * (1.0 + float(np.abs(duals).max()))
    with np.errstate(invalid="ignore"):  # infinite bounds: never active
        off_lower = (duals < -tol) & (cz - l > COMPLEMENTARITY * (1.0 + np.abs(l)))
        off_upper = (duals > tol) & (u - cz > COMPLEMENTARITY * (1.0 + np.abs(u)))
    return not (np.count_nonzero(off_lower) or np.count_nonzero(off_upper))


CONE_SUPPORT = 1e-6
"""A row is part of a combination of rows at their bounds (``_Run._close_slabs``) when its
weight exceeds this fraction of the largest one."""
EXACT_FLOOR = 1e-12
"""Rows leaving the rows in force whose components in ``Z`` are all below this (relative to
``|d_i|``: a later unit step moves them by no more) leave ``Z`` as it is (see
:func:`_exact_null`)."""
EXACT_RANK = 1e-14
"""Pivoted-Cholesky cutoff of :func:`_exact_null`, relative to the largest ``|d_i|^2``: a row
within ``1e-7 |d_i|`` of the span of the rows before it counts as dependent on them."""
EXACT_LIMIT = 1e-7
"""Largest change of ``Z`` made by :func:`_exact_null` (larger: ``Z`` is kept as it is)."""


_EPS = float(np.finfo(float).eps)
CONE_SCREEN = 4.0
"""Safety factor of the rank screen of ``_Run._close_slabs`` (:func:`_full_row_rank`) over
the round-off bound of the Gram matrix and its Cholesky factorisation."""


def _full_row_rank(O: FloatArray, tol: float) -> bool:
    r"""Whether every singular value of ``O`` (``m x r``) certainly exceeds ``tol``.

    The cheap screen of ``_Run._close_slabs``: a closed cone needs a left singular vector
    of ``O`` with singular value ``<= tol`` (or ``m > r``). ``O O^T - s I`` is positive
    definite iff ``sigma_min(O)^2 > s``; with ``s = tol^2 + delta``, ``delta =``
    :data:`CONE_SCREEN` ``(m + r + 2) m eps max_i |o_i|^2`` (a bound on the round-off of the
    Gram matrix and of its Cholesky factorisation, Higham, *Accuracy and Stability of
    Numerical Algorithms*, thm. 10.3), a Cholesky factorisation that completes with
    positive pivots proves ``sigma_min(O) > tol`` by more than the SVD's own round-off, so
    the SVD would find no singular value at or below the cutoff. False (the SVD decides)
    otherwise: ``m > r``, or ``sigma_min(O)`` below about ``sqrt(delta)`` (~1e-7 for unit
    rows). The compiled twin is ``kernels._full_row_rank``.
    """
    m, r = O.shape
    if m > r:
        return False
    G = O.dot(O.T)
    diagonal = G.flat[:: m + 1]  # a copy
    shift = tol * tol + CONE_SCREEN * (m + r + 2) * m * _EPS * float(diagonal.max())
    G.flat[:: m + 1] = diagonal - shift
    try:
        np.linalg.cholesky(G)
    except np.linalg.LinAlgError:
        return False
    return True


def _exact_null(Z: FloatArray, D: FloatArray) -> FloatArray:
    r"""``Z`` without its residual components along the rows ``D`` (``Z`` stays orthonormal).

    Rows leave the rows in force when a level fixes them (binding, ``_Run._fix_binding``) or
    when the basis can no longer move them (``_Run._drop_constant_rows``); both decisions
    keep components ``E = D Z`` up to the absolute singular-value cutoff (or
    :data:`CONSTANT_ROW` ``|d_i|``), and a later step ``Z dy`` moves such a row off its bound
    by ``E dy`` (up to 1.6e-9 on the joint-limit rows of the Alex ik set). The smallest
    correction ``X`` with ``D X = E`` is removed: ``Z <- Z - X``, ``X = D_P^T (D_P D_P^T)^{-1}
    E_P`` over the rows whose components exceed :data:`EXACT_FLOOR` (all rows when the
    others would then exceed it), ``P`` those a pivoted Cholesky factorisation of their
    ``D D^T`` keeps (:data:`EXACT_RANK`; rows dependent on them follow). ``X`` is of the
    size of ``E``, so ``Z - X`` is orthonormal to ``|E|^2``. Skipped when ``E`` is below
    :data:`EXACT_FLOOR` or ``X`` exceeds :data:`EXACT_LIMIT` (rows nearly dependent). The
    compiled twin is ``kernels._exact_null``.
    """
    E = D.dot(Z)
    floors = EXACT_FLOOR * np.sqrt(np.einsum("ij,ij->i", D, D))
    big = np.abs(E).max(axis=1) > floors
    if not np.count_nonzero(big):
        return Z
    rows = np.flatnonzero(big)
    out = _exact_correction(Z, D, E, rows)
    if out is None:
        return Z
    if rows.size < D.shape[0]:  # the other rows: still below the floor, or all at once
        rest = ~big
        if np.count_nonzero(np.abs(D[rest].dot(out)).max(axis=1) > floors[rest]):
            out = _exact_correction(Z, D, E, np.arange(D.shape[0]))
            return Z if out is None else out
    return out


def _exact_correction(
    Z: FloatArray, D: FloatArray, E: FloatArray, rows: NDArray[np.intp]
) -> FloatArray | None:
    """``Z - X`` with ``D_S X = E_S`` on the rows ``S = rows`` (see :func:`_exact_null`).

    None when no row is kept or ``X`` exceeds :data:`EXACT_LIMIT`.
    """
    DS = D[rows]
    G = DS.dot(DS.T)
    L, piv, rank, info = _dpstrf(G, EXACT_RANK * float(G.diagonal().max()), 1)  # tol, lower
    if info < 0 or rank == 0:
        return None
    kept = rows[piv[:rank] - 1]
    W, info = _dpotrs(L[:rank, :rank], E[kept], 1)  # lower
    if info != 0:
        return None
    X = D[kept].T.dot(W)
    if float(np.abs(X).max()) > EXACT_LIMIT:
        return None
    return np.subtract(Z, X, order="F")


def _refine(
    data: LevelData, guess: ActiveSet, sv_tol: float
) -> tuple[FloatArray, ActiveSet, FloatArray] | None:
    """The closed form on the active set ``guess`` detected at a QP's solution, corrected.

    The rows in force are checked first to their lean-path bounds (hard rows to
    :data:`HARD_TOLERANCE`); at a degenerate vertex (more rows within round-off of their
    bounds than the closed form can hold) no set meets those, and the rows in force are
    checked to :data:`PRIMAL_TOLERANCE` instead, as the QP's own solution is.
    """
    refined = solve_from(data, guess, sv_tol, _REFINE_STEPS)
    if refined is None:
        tight = data.lo_margin, data.up_margin
        data.primal_margins()
        refined = solve_from(data, guess, sv_tol, _REFINE_STEPS)
        data.lo_margin, data.up_margin = tight
    return refined


def _search_steps(k: int, r: int) -> int:
    """Step budget of the active-set search.

    Each row that binds (at most ``r`` independent ones) may join, leave and join again
    on the way (measured on the Alex probe: up to 65 steps for 20 binding rows of 27).
    """
    return 3 * min(k, r) + 16


def _scale_objective(H: FloatArray, g: FloatArray, r: int) -> None:
    """Scale ``1/2 z^T H z + g^T z`` in place to a unit largest diagonal of ``H`` (if smaller).

    ``H = [[M^T M, 0], [0, I]]`` (the slack block ``I`` from ``r`` on, written once by
    :meth:`HierarchySolver._buffers`, is set to the scale itself). The minimiser is the same;
    the QP's curvatures are then of the order of its unit constraint rows.
    """
    top = float(H[:r, :r].diagonal().max()) if r else 0.0
    if H.shape[0] > r:
        top = max(top, 1.0)
    if not (0.0 < top < 1.0):  # only small curvatures are scaled up (they make it crawl)
        return
    scale = 1.0 / top
    H[:r, :r] *= scale
    g[:r] *= scale
    if H.shape[0] > r:
        np.fill_diagonal(H[r:, r:], scale)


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


def stacked_rows(
    levels: Sequence[Level], hard: Sequence[Level]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray] | None:
    """The levels' rows and the hard rows, each stacked, read where they already are.

    When every level and then every hard block are consecutive rows of one stack
    (``Level._trusted``'s ``stack``, as :meth:`wbqp.control.TaskStack.solver_levels`
    builds them), returns ``(A, lower, upper)`` of the levels and of the hard rows as
    views of that stack: the values :func:`numpy.concatenate` of the blocks gives, not
    copied. Otherwise None.
    """
    if not levels:
        return None
    first = vars(levels[0]).get("_stack")
    if first is None:
        return None
    stack, start, _ = first
    split = _end_of_run(levels, stack, start)
    end = None if split is None else _end_of_run(hard, stack, split)
    if end is None:
        return None
    A, lower, upper = stack
    return (
        A[start:split], lower[start:split], upper[start:split],
        A[split:end], lower[split:end], upper[split:end],
    )  # fmt: skip


def _end_of_run(blocks: Sequence[Level], stack: object, start: int) -> int | None:
    """The row after ``blocks`` when they are consecutive rows of ``stack`` from ``start``."""
    end = start
    for block in blocks:
        rows = vars(block).get("_stack")
        if rows is None or rows[0] is not stack or rows[1] != end:
            return None
        end = rows[2]
    return end


def _checked(
    levels: LevelsArg, constraints: ConstraintsArg
) -> tuple[list[Level], list[Level], int, int]:
    """The levels and hard blocks as lists, the number of variables and the rows in force.

    The capacity counts every inequality row (hard ones, then the fixed ones of solved
    levels: the most rows in force a run can have).

    Raises:
        InvalidInput: for an item that is not a :class:`Level`, no item at all, or levels
            that disagree on the number of variables.
    """
    levels = list(levels)
    hard = _as_level_list(constraints)
    for item in levels:
        if not isinstance(item, Level):
            raise InvalidInput(f"levels must be Level objects, got {type(item).__name__}")
    every = hard + levels
    if not every:
        raise InvalidInput("solve() needs at least one level or constraint")
    n = every[0].A.shape[1]
    capacity = 0
    for item in every:
        if item.A.shape[1] != n:
            raise InvalidInput(
                f"all levels must have the same number of variables: {every[0]!r} has "
                f"{n}, {item!r} has {item.n}"
            )
        capacity += item.inequality_rows.size
    return levels, hard, n, capacity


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
        levels, hard, n, capacity = _checked(levels, constraints)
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
        # The rows that bind at the last level's optimum (positive multipliers): held rows
        # in force (indices into C[:k]) and level inequality rows held violated (indices into
        # the level's A_I); see _note_binding and _fix_binding.
        self._binding_force: NDArray[np.intp] = _NO_ROWS
        self._binding_values: FloatArray = _NO_VALUES  # their signed multipliers
        self._binding_level: NDArray[np.intp] = _NO_ROWS

    # ------------------------------------------------------------------ main loop
    def execute(self, first: int = 0, state: Any = None) -> FloatArray:
        """Solve the levels from ``first`` on (and the final step); returns ``x``.

        ``state`` (a :class:`.compiled.KernelResult`): where the compiled cascade stopped,
        before level ``first`` (its rows in force are in the run buffers). None: from the
        start (``first`` is then 0).
        """
        solver = self.solver
        if state is not None:
            x0 = state.x
            Z = state.Z
            self.k = state.k
            self.feasible_point_known = state.feasible
            self.closed_form = state.closed_form
            if state.at_origin:
                self._origin = x0
            # (the kernel fixed the closed cones of level ``first`` before it stopped)
            return self._levels_from(first, x0, Z, closed=True)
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
                    self._push(c.A[rows], np.array((c.lower[rows], c.upper[rows])), hard=True)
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
        return self._levels_from(0, x0, Z)

    def _levels_from(
        self, first: int, x0: FloatArray, Z: FloatArray, closed: bool = False
    ) -> FloatArray:
        """The levels from ``first`` on, then the final step (see :meth:`execute`).

        ``closed``: the closed cones of level ``first`` are already fixed
        (:meth:`_close_slabs`; the compiled cascade stopped there).
        """
        solver = self.solver
        for index in range(first, len(self.levels)):
            level = self.levels[index]
            if not level.A.shape[0] or not Z.shape[1]:
                continue
            if not (closed and index == first):
                Z = self._close_slabs(x0, Z)
                if not Z.shape[1]:
                    continue
            if level.inequality_rows.size:
                x0, Z = self._inequality_level(index, level, x0, Z)
            else:
                x0, Z = self._equality_level(index, level.A, level.lower, x0, Z)

        if solver.regularization > 0.0 and Z.shape[1] > 0:
            if not (closed and first == len(self.levels)):
                Z = self._close_slabs(x0, Z)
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
        self._binding_force = self._binding_level = _NO_ROWS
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
            self._binding_force = self._binding_level = _NO_ROWS
            return x_new, np.zeros((self.n, 0))
        return x_new, self._fix_binding(rotated[:, p:])

    def _inequality_level(
        self, index: int, level: Level, x0: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Rows with inequalities: solved unless already met at ``x0``; then fix the rows."""
        self._binding_force = self._binding_level = _NO_ROWS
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
        held = self._binding_level
        if held.size:
            violation = np.maximum(
                np.maximum(l_I.take(held) - ax.take(held), ax.take(held) - u_I.take(held)), 0.0
            )
            Z = self._fix_binding(Z, A_I, violation)
        else:
            Z = self._fix_binding(Z)
        fixed = self._binding_level
        if fixed.size:  # fixed as equalities by _fix_binding: only the others are pushed
            free = np.ones(A_I.shape[0], dtype=bool)
            free[fixed] = False
            A_I, bounds, ax = A_I[free], bounds[:, free], ax[free]
            self._cx = self._cx_for = None
            self._binding_level = _NO_ROWS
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
        """The level's new ``x`` in closed form on a guessed set, else by :meth:`_level`.

        Bounded guessing (each attempt: one closed-form solve and its KKT check):

        1. the set of the level's last solve, corrected up to ``active_set_steps`` times
           (skipped when that solve needed the search: the set is moving);
        2. for a level without inequality rows of its own, the bounded dual active-set
           search (:func:`.search.find_active_set`), warm-started from that set, or from
           the set before it when the set is moving (a saturated level often alternates
           between two sets from one tick to the next), then from none; the closed form on
           the set it finds. Other levels try the set before instead, corrected once.

        Only then the QP (whose solution is refined in closed form).
        """
        solver = self.solver
        k = self.k
        r = Z.shape[1]
        m_I = 0 if rows is None else rows.A.shape[0]
        signature = (r, k, 0 if M is None else M.shape[0], m_I)
        start = _stored_set(solver._active_sets, slot, signature) or EMPTY
        cx = self._cx if self._cx_for is x0 else None
        if cx is None:
            cx = self.C[:k].dot(x0)
        in_force = self._buffers.in_force(k)
        moving = solver._unsettled.get(slot, False)
        sv_tol = solver.sv_tolerance

        searchable = rows is None and rhs is not None
        found = None
        if not (moving and searchable):
            found = fast.solve_level(
                in_force,
                cx,
                M,
                rhs,
                space,
                rows,
                x0,
                Z,
                rotated,
                start,
                sv_tol,
                solver.active_set_steps,
            )
        older = None
        if found is None:
            older = _stored_set(solver._older_sets, slot, signature)
        if found is None and older is not None and not searchable:
            found = fast.solve_level(
                in_force, cx, M, rhs, space, rows, x0, Z, rotated, older, sv_tol, 1
            )
        searched = False
        if found is None and rhs is not None and rows is None:
            searched = True
            # A moving set alternates: the set before the last one is the nearer start.
            warm = older if moving and older is not None else start
            budget = _search_steps(k, r)
            for origin in (warm, None):
                proposed = solver._find_active_set(in_force, cx, M, rhs, Z, origin, budget)
                if proposed is not None:
                    found = fast.solve_level(
                        in_force, cx, M, rhs, space, rows, x0, Z, rotated, proposed, sv_tol, 1
                    )
                if found is not None or origin is None or origin.empty:
                    break
        if found is not None:
            # Moving while the search had to change the set; settled once it keeps it.
            solver._unsettled[slot] = searched and not _same_set(found.guess, start)
            if found.guess is not start:  # (the stored set passed: nothing to store)
                self._store_set(slot, signature, found.guess)
            self._note_binding(found.guess, found.lam)
            self.closed_form += 1
            self._cx, self._cx_for = found.cx, found.x
            if found.ax is not None:
                self._ax, self._ax_for = found.ax, found.x
            return found.x
        # The reference closed form would retry the same corrections from the same set: the
        # QP decides (its solution is then refined in closed form).
        if rows is None:
            y = self._level(slot, M, rhs, space, None, None, None, x0, Z, tried=True)
        else:
            y = self._level(
                slot, M, rhs, space, rows.A, rows.shifted[0], rows.shifted[1], x0, Z, tried=True
            )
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
        tried: bool = False,
    ) -> FloatArray:
        """Solve level ``slot`` in ``y`` (``x = x0 + Z y``); see :mod:`.active_set`.

        ``min 1/2 |M y - rhs|^2 + 1/2 |w|^2`` (``M = None`` with ``rhs``: the identity, the
        final step) subject to the rows in force (``l - C x0 <= C Z y <= u - C x0``) and the
        slack rows ``l_I <= A_I Z y - w <= u_I``. First in closed form on the active set of
        the previous tick (or the empty one), corrected a few times; then by the QP, whose
        solution is refined in closed form on its own active set when the KKT check passes.
        ``tried``: the lean path already tried the closed form (straight to the QP).

        The QP's objective is scaled to a unit largest diagonal of ``H`` (same minimiser):
        a level of fingertip rows has curvatures ``|J|^2 ~ 1e-2`` against unit constraint rows,
        and ProxSuite's proximal and penalty defaults then crawl to its tolerance (hundreds
        to thousands of iterations on a semidefinite ``H``; ~50 once scaled).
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
        # The check bounds of the rows in force are the lean path's (hard rows: to
        # HARD_TOLERANCE), never looser than the bounds the QP is given.
        data.lo_margin = np.minimum(self.chk[0, :k] - cx0, l[:k])
        data.up_margin = np.maximum(self.chk[1, :k] - cx0, u[:k])
        if A_I is not None and l_I is not None and u_I is not None:
            np.matmul(A_I, Z, out=C[k:, :r])
            l[k:] = l_I
            u[k:] = u_I
            data.set_level_rows(C[k:, :r], l[k:], u[k:])
        signature = (r, k, 0 if M is None else M.shape[0], m_I)
        steps = solver.active_set_steps
        if solver.active_set and not tried:
            start = _stored_set(solver._active_sets, slot, signature) or EMPTY
            found = solve_from(data, start, solver.sv_tolerance, steps)
            if found is not None:
                self._store_set(slot, signature, found[1])
                self._note_binding(found[1], found[2])
                self.closed_form += 1
                return found[0]
        if not solver.active_set and M is not None and space is not None:
            # QP only: the QP's cost is the rank-p part of M (the absolute singular-value
            # cutoff of the closed forms). Rows below it would otherwise be scaled up to
            # unit curvature by _scale_objective (round-off made a direction: ProxSuite
            # then reports the level infeasible); without rank nothing moves.
            if not space.rank and A_I is None:
                self._note_binding(EMPTY, None)
                return np.zeros(r)
            if space.rank < M.shape[0]:
                Q1 = space.Q[:, : space.rank]
                M = M.dot(Q1).dot(Q1.T)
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
        _scale_objective(H, g, r)
        solver._unsettled[slot] = True
        z, _ = self._solve_qp(slot, H, g, C, l, u, x0)
        y = z[:r]
        if not solver.active_set:
            # QP only: no closed form, but the rows that bind at the QP's optimum (rows in
            # force with a positive multiplier, level rows held violated) are still fixed
            # for the later levels (_fix_binding), or those are left a set without interior.
            self._note_binding(*detect_with_multipliers(data, y))
            return y
        if solver.active_set:
            # The QP's solution is only accurate to its tolerance: refine it in closed form on
            # its active set, with corrections enough to cross a degenerate vertex (a level
            # with singular cost rows can leave ProxSuite's answer ~1e-6 off the optimum).
            guess_set = detect(data, y)
            refined = _refine(data, guess_set, solver.sv_tolerance)
            if refined is None and solver._fallback is not None:
                # Polish with the fallback (an active-set solver: its vertex is exact, and
                # unlike ProxSuite's iterate it is the same in every process).
                polished = solver._fallback.solve(slot, H, g, C, l, u, True, True)
                self.iterations += polished.iterations
                if self._accept(polished, C, l, u):
                    assert polished.z is not None
                    y = polished.z[:r]
                    guess_set = detect(data, y)
                    refined = _refine(data, guess_set, solver.sv_tolerance)
                    self.events.append(
                        f"level {slot}: QP solution polished by {solver._fallback.name}"
                    )
            if refined is not None:
                y, guess_set, lam = refined
                self._note_binding(guess_set, lam)
            else:
                self.events.append(f"level {slot}: QP solution kept (active-set refinement failed)")
                # detect() keeps only rows with a positive multiplier (NNLS weight).
                self._note_binding(guess_set, None)
            self._store_set(slot, signature, guess_set)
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
        # QP only: every attempt cold (no closed form corrects a warm start's inaccuracy:
        # warm, ProxSuite 0.8 stopped up to 1e-6 above a level's optimum on the planar
        # exchange); the second attempt is then a cold retry as well.
        for retry in (False, True):
            cold = retry or not solver.active_set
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
        """A backend's ``z`` is used only if finite and within ``check_tolerance`` of ``[l, u]``.

        QP only (``active_set=False``, no closed form refines the answer): also only if its
        multipliers, when the backend gives them, are complementary (see
        :func:`_complementary`).
        """
        z = result.z
        if not result.ok or z is None or not np.isfinite(z).all():
            return False
        if C.shape[0] == 0:
            return True
        cz = C @ z
        worst = max(float((l - cz).max()), float((cz - u).max()))
        if worst > self.solver.check_tolerance * (1.0 + float(np.abs(cz).max())):
            return False
        if not self.solver.active_set and result.duals is not None:
            return _complementary(result.duals, cz, l, u)
        return True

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
        self._push(hard.A, np.array((hard.lower, hard.upper)), hard=True)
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
        hard: bool = False,
    ) -> None:
        """Add rows ``bounds[0] <= A x <= bounds[1]`` (widened by ``fix_tolerance``).

        ``ax = A x`` (optional) extends the kept ``C x`` when it was computed at that ``x``.
        ``hard``: hard rows, held at their own bounds and checked to :data:`HARD_TOLERANCE`.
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
        solver = self.solver
        if hard:
            LU[...] = bounds
            np.multiply(scale, solver._hard_check_steps, out=chk)
        else:
            np.multiply(scale, solver._fix_steps, out=LU)
            LU += bounds
            np.multiply(scale, solver._check_steps, out=chk)
        chk += bounds
        if self._cx is not None and self._cx_for is x and ax is not None and self._cx.size == k:
            self._cx = np.concatenate((self._cx, ax))
        else:
            self._cx = self._cx_for = None
        self.k = e

    def _store_set(self, slot: int, signature: tuple[int, ...], guess: ActiveSet) -> None:
        """Keep ``guess`` as the slot's set, and the set it replaces (if different) as the older."""
        solver = self.solver
        stored = solver._active_sets.get(slot)
        if stored is not None and stored[0] == signature and _same_set(stored[1], guess):
            return
        if stored is not None:
            solver._older_sets[slot] = stored
        solver._active_sets[slot] = (signature, guess)

    def _note_binding(self, guess: ActiveSet, lam: Sequence[float] | FloatArray | None) -> None:
        """Remember the rows that may bind at the level's optimum ``guess`` (:meth:`_fix_binding`).

        ``lam``: multipliers of the held rows in force (order of :attr:`ActiveSet.held`;
        lower-bound rows ``>= 0``, upper-bound rows ``<= 0``). ``None`` (a set detected at a
        QP's solution, without exact multipliers): no row is fixed.
        """
        held = guess.held
        if lam is None or not held.size or not len(lam):
            self._binding_force, self._binding_values = _NO_ROWS, _NO_VALUES
        else:
            values = np.asarray(lam, dtype=np.float64)
            self._binding_force = held
            self._binding_values = values * np.where(guess.side == 0, 1.0, -1.0)
        self._binding_level = guess.violated if lam is not None else _NO_ROWS

    def _fix_binding(
        self, Z: FloatArray, A_I: FloatArray | None = None, violation: FloatArray | None = None
    ) -> FloatArray:
        r"""Fix the rows that bind at the level's optimum as equalities; returns the new ``Z``.

        Strict priorities keep every later solution in the level's optimal set ``S_k``. A row
        in force held with a positive multiplier ``lambda_i``, and a level row held violated
        (multiplier: its violation), are implicit equalities of ``S_k``: the optimality
        condition ``sum_i lambda_i c_i^T Z = 0`` on the null space of the level's equality
        rows (a level with a conflict) makes ``c_i Z y = 0`` for every feasible ``y`` (each
        ``lambda_i c_i Z y >= 0`` and their sum vanishes). Kept as inequalities, they leave
        later levels a feasible set without interior (a slab as thick as the round-off
        allowance, through a degenerate vertex): QP solvers crawl or report it infeasible, and
        the held rows of a closed form are dependent. Fixed here, as the hierarchical QP of
        Escande, Mansard and Wieber (IJRR 2014, sec. 4) fixes its active constraints, they
        leave ``Z`` (``Z <- Z null(G Z)``, ``G`` the binding rows, one rank-revealing
        factorisation with the absolute cutoff) and the rows in force.

        A row binds when its multiplier exceeds :data:`BINDING_TOLERANCE` ``(1 + largest
        multiplier)``: a conflict at the level of the round-off allowance (rows held at their
        widened bounds) fixes nothing, as it would forbid later levels the interior.

        ``A_I``: the level's inequality rows; ``violation``: by how much each row held
        violated misses its bound (its multiplier). Both None for a level without them.
        Returns the new ``Z``; sets ``self._binding_level`` to the level rows it fixed.
        """
        force = self._binding_force
        values = self._binding_values
        level = self._binding_level if A_I is not None and violation is not None else _NO_ROWS
        self._binding_force, self._binding_values = _NO_ROWS, _NO_VALUES
        self._binding_level = _NO_ROWS
        if not (force.size or level.size) or not Z.shape[1]:
            return Z
        top = max(
            float(np.abs(values).max()) if values.size else 0.0,
            float(violation.max()) if level.size and violation is not None else 0.0,
        )
        threshold = BINDING_TOLERANCE * (1.0 + top)
        force = force[values > threshold]
        if level.size and violation is not None:
            level = level[violation > threshold]
        self._binding_level = level
        if not (force.size or level.size):
            return Z
        blocks = []
        if level.size and A_I is not None:
            blocks.append(A_I[level])
        if force.size:
            blocks.append(self.C[force])
        G = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
        return self._fix_rows(Z, G, force)

    def _fix_rows(self, Z: FloatArray, G: FloatArray, force: NDArray[np.intp]) -> FloatArray:
        """Fix the rows ``G`` as equalities (``Z <- Z null(G Z)``); ``force`` leave those in force.

        One rank-revealing factorisation of ``G Z`` (absolute cutoff); the rows ``force``
        (indices into ``C[:k]``) and the rows the new basis can no longer move
        (:meth:`_drop_constant_rows`) leave the rows in force, and :func:`_exact_null` removes
        their residual components from the basis. Returns the new ``Z``.
        """
        space = RowSpace(G.dot(Z), self.solver.sv_tolerance, null_needed=True)
        if space.rank:
            Z = space.rotate(Z)[:, space.rank :]
        dropped = self.C[force] if force.size else None
        if force.size:
            self._drop_rows(force)
        constant = self._drop_constant_rows(Z)
        if constant is not None:
            dropped = constant if dropped is None else np.concatenate((dropped, constant))
        if dropped is not None and Z.shape[1]:
            Z = _exact_null(Z, dropped)
        return Z

    def _close_slabs(self, x0: FloatArray, Z: FloatArray) -> FloatArray:
        r"""Fix the rows in force that the basis ``Z`` can only keep at their bounds.

        Without their widening, hard rows can close a cone: at ``x0`` rows ``i`` sit at a
        bound (within their check allowance, :data:`HARD_TOLERANCE` ``(1 + |b|)``), and
        their oriented rows in the remaining basis, ``o_i = s_i c_i Z`` (``s_i = +1`` at the
        upper bound, ``-1`` at the lower one; feasible moves have ``o_i y <= 0``), have a
        positive combination ``sum_i lambda_i o_i = 0`` up to the absolute singular-value
        cutoff. Then every feasible ``y`` has ``o_i y = 0``: the rows are implicit equalities
        (on Alex's hand-over, the rate bounds of finger joints that the earlier levels leave
        coupled, e.g. ``dq_20 <= 1`` and ``dq_22 <= 1`` both at 1 and opposite in ``Z``,
        residual 7.9e-11, or ``dq_19 >= -1``, ``dq_20 <= 1``, ``dq_22 <= 1``). Kept as
        inequalities, no active set of a later level is both regular and feasible: held
        together the rows are dependent (the closed forms reject the set), and holding fewer
        leaves the others off their bounds by the residual times the step (4e-12, outside
        their allowance), so the QP decides and the set detected at its solution fails the
        same way. The old widening (``fix_tolerance``) kept such rows 2e-9 apart.

        The rows at a bound are found at ``x0`` (within their allowance on either side: a row
        violated at ``x0`` is not at its bound); the singular value decomposition of their ``o_i``
        gives the combinations below the cutoff (left singular vectors), and a combination whose
        weights above ``1e-6`` of its largest are all of one sign is a closed cone (the SVD runs
        only when the cheap screen :func:`_full_row_rank`, a Cholesky factorisation of the shifted
        ``O O^T``, cannot prove every singular value above the cutoff: 5 of 506 checks on the ``ik``
        set): its rows are fixed as the binding rows of a level are (:meth:`_fix_rows`: the basis
        loses their directions, they leave the rows in force, :func:`_exact_null` removes the
        residual, so later steps move none of them). A row at both its bounds (a range narrower than
        its allowance) is fixed alike. Each fixed row keeps its value at ``x0``, within its check
        bounds: the later levels lose at most its allowance, and hard rows stay at their bounds. A
        closed cone found only as a combination of several such singular vectors is left to the
        closed forms and the QP. The compiled twin is ``kernels._close_slabs``.
        """
        k = self.k
        r = Z.shape[1]
        if k < 1 or not r:
            return Z
        cx = self._cx if self._cx_for is x0 and self._cx is not None else None
        if cx is None or cx.size != k:
            cx = self.C[:k].dot(x0)
        l, u = self.l[:k], self.u[:k]
        with np.errstate(invalid="ignore"):  # inf - inf: an infinite side is never at bound
            # at a bound within its allowance, not past it (a violated row closes nothing:
            # the level's QP must meet it, or find the hard rows infeasible)
            at_lo = np.abs(cx - l) <= l - self.chk[0, :k]
            at_up = np.abs(u - cx) <= self.chk[1, :k] - u
        n_lo = np.count_nonzero(at_lo)
        n_up = np.count_nonzero(at_up)
        if n_lo + n_up < 2:
            return Z
        closed = at_lo & at_up
        lower, upper = np.flatnonzero(at_lo), np.flatnonzero(at_up)
        O = np.concatenate((-self.C[lower], self.C[upper])).dot(Z)
        rows = np.concatenate((lower, upper))
        tol = self.solver.sv_tolerance
        # No singular value at or below the cutoff (the cheap screen): the SVD finds nothing.
        if not _full_row_rank(O, tol):
            U, sigma, _ = np.linalg.svd(O)
            for q in range(rows.size):
                if q < sigma.size and sigma[q] > tol:
                    continue
                w = U[:, q]
                top = float(np.abs(w).max())
                support = np.abs(w) > CONE_SUPPORT * top
                if np.count_nonzero(support) > 1 and (
                    not np.count_nonzero(w[support] < 0.0) or not np.count_nonzero(w[support] > 0.0)
                ):
                    closed[rows[support]] = True
        if not np.count_nonzero(closed):
            return Z
        force = np.flatnonzero(closed)
        self._cx, self._cx_for = cx, x0
        return self._fix_rows(Z, self.C[force], force)

    def _drop_constant_rows(self, Z: FloatArray) -> FloatArray | None:
        """Remove the rows in force that the basis ``Z`` can no longer move.

        After binding rows are fixed, rows that depend on them (and on the fixed equalities)
        keep a component ``|c_i Z|`` of round-off size, or at most
        :data:`CONSTANT_ROW` ``|c_i|``: held by a later level they would make its working
        set degenerate (the closed forms reject such sets; a QP would decide instead). They
        are met at the current ``x`` and a later step ``Z dy`` moves them by at most
        ``CONSTANT_ROW |c_i| |dy|`` (:func:`_exact_null` then removes that component).

        Returns the rows dropped (None: none).
        """
        k = self.k
        if not k or not Z.shape[1]:
            return None
        C = self.C[:k]
        CZ = C.dot(Z)
        constant = np.einsum("ij,ij->i", CZ, CZ) <= CONSTANT_ROW**2 * np.einsum("ij,ij->i", C, C)
        if not np.count_nonzero(constant):
            return None
        rows = np.flatnonzero(constant)
        dropped = C[rows]
        self._drop_rows(rows)
        return dropped

    def _drop_rows(self, rows: NDArray[np.intp]) -> None:
        """Remove rows (indices into ``C[:k]``) from the rows in force, keeping the order."""
        k = self.k
        keep = np.ones(k, dtype=bool)
        keep[rows] = False
        kept = np.flatnonzero(keep)
        e = kept.size
        self.C[:e] = self.C[kept]
        self.LU[:e] = self.LU[kept]
        self.chk[:, :e] = self.chk[:, kept]
        if self._cx is not None and self._cx.size == k:
            self._cx = self._cx[kept]
        else:
            self._cx = self._cx_for = None
        self.k = e

    def _meets_inequalities(self, x: FloatArray) -> bool:
        k = self.k
        if k == 0:
            return True
        cx = self.C[:k] @ x
        return bool((cx >= self.l[:k]).all() and (cx <= self.u[:k]).all())
