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

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InfeasibleConstraints, InvalidInput, SolverFailure, UnknownBackend
from .backends import QPBackend, QPResult, available_backends, default_fallback, make_backend
from .level import Level
from .solution import SOLVED, SOLVED_AFTER_RETRY, SOLVED_BY_FALLBACK, Solution

FloatArray = NDArray[np.float64]
LevelsArg = Sequence[Level]
ConstraintsArg = Level | Sequence[Level] | None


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
        self._eye_cache: dict[int, FloatArray] = {}

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget all warm-start state (the next solve is cold)."""
        self._backend.reset()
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
        run = _Run(self, list(levels), _as_level_list(constraints))
        x = run.execute()
        violations = np.array([lv.violation_norm(x) for lv in run.levels], dtype=np.float64)
        hard = max((float(c.violation(x).max(initial=0.0)) for c in run.constraints), default=0.0)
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
            level_names=tuple(lv.name for lv in run.levels),
            events=tuple(run.events),
        )

    # ------------------------------------------------------------------ helpers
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


class _Run:
    """State of one cascade solve (kept apart so the solver object stays reentrant-simple)."""

    def __init__(self, solver: HierarchySolver, levels: list[Level], constraints: list[Level]):
        for item in levels:
            if not isinstance(item, Level):
                raise InvalidInput(f"levels must be Level objects, got {type(item).__name__}")
        every = constraints + levels
        if not every:
            raise InvalidInput("solve() needs at least one level or constraint")
        n = every[0].n
        for item in every:
            if item.n != n:
                raise InvalidInput(
                    f"all levels must have the same number of variables: {every[0]!r} has "
                    f"{n}, {item!r} has {item.n}"
                )
        self.solver = solver
        self.levels = levels
        self.constraints = constraints
        self.n = n
        self.iterations = 0
        self.qp_solves = 0
        self.retried = False
        self.fallback_used = False
        self.primary_used = False
        self.events: list[str] = []
        self.feasible_point_known = False
        # Inequality rows in force (hard ones, then the fixed ones of solved levels).
        capacity = sum(int((~c.is_equality).sum()) for c in constraints) + sum(
            int((~lv.is_equality).sum()) for lv in levels
        )
        self.C = np.empty((capacity, n))
        self.l = np.empty(capacity)
        self.u = np.empty(capacity)
        # The same bounds widened by the round-off allowance, as the QPs see them.
        self.l_relaxed = np.empty(capacity)
        self.u_relaxed = np.empty(capacity)
        self.k = 0
        self.hard_rows = 0

    # ------------------------------------------------------------------ main loop
    def execute(self) -> FloatArray:
        solver = self.solver
        n = self.n
        x0 = np.zeros(n)
        Z = solver._eye(n)
        # Hard equalities: fixed once; hard inequalities: kept in every QP.
        eq_blocks = [(c.A[c.is_equality], c.lower[c.is_equality]) for c in self.constraints]
        eq_blocks = [(A, b) for A, b in eq_blocks if A.shape[0]]
        if eq_blocks:
            A_eq = np.concatenate([A for A, _ in eq_blocks])
            b_eq = np.concatenate([b for _, b in eq_blocks])
            x0, Z = self._least_squares_fix(A_eq, b_eq, x0, Z)
            residual = float(np.max(np.abs(A_eq @ x0 - b_eq)))
            if residual > 1e-7 * (1.0 + float(np.max(np.abs(b_eq)))):
                raise InfeasibleConstraints(
                    f"hard equality constraints are inconsistent (least-squares residual "
                    f"{residual:.3g})"
                )
        for c in self.constraints:
            ineq = ~c.is_equality
            if ineq.any():
                self._push(c.A[ineq], c.lower[ineq], c.upper[ineq])
        self.hard_rows = self.k
        self.feasible_point_known = self._meets_inequalities(x0)

        for index, level in enumerate(self.levels):
            if level.m == 0 or Z.shape[1] == 0:
                continue
            x0, Z = self._solve_level(index, level, x0, Z)

        if solver.regularization > 0.0 and Z.shape[1] > 0:
            x0 = self._regularize(len(self.levels), x0, Z)
        if not np.all(np.isfinite(x0)):  # defensive: every accepted step is checked
            raise SolverFailure("the cascade produced a non-finite x")
        return x0

    # ------------------------------------------------------------------ one level
    def _solve_level(
        self, index: int, level: Level, x0: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        eq = level.is_equality
        has_ineq = not bool(eq.all())
        A_E = level.A[eq] if has_ineq else level.A
        b_E = level.lower[eq] if has_ineq else level.lower
        M = A_E @ Z
        rhs = b_E - A_E @ x0
        if has_ineq:
            ineq = ~eq
            A_I = level.A[ineq]
            l_I = level.lower[ineq]
            u_I = level.upper[ineq]
            ax0 = A_I @ x0
            # Already met at x0: nothing to optimise, only fix the rows.
            tol = self.solver.fix_tolerance
            if np.all(np.abs(rhs) <= tol) and np.all(ax0 >= l_I) and np.all(ax0 <= u_I):
                x_new = x0
            else:
                x_new = self._level_qp(index, M, rhs, A_I, l_I - ax0, u_I - ax0, x0, Z)
            Z_new = self._null_space_update(M, Z) if M.shape[0] else Z
            ax = A_I @ x_new
            slack = tol * (1.0 + np.abs(ax))
            self._push(A_I, np.minimum(l_I, ax) - slack, np.maximum(u_I, ax) + slack)
            return x_new, Z_new
        # Equality-only level: least-squares step, then the QP if it breaks an inequality.
        y, Vt_null = self._lstsq(M, rhs)
        x_ls = x0 + Z @ y
        if self._meets_inequalities(x_ls):
            self.feasible_point_known = True
            return x_ls, Z @ Vt_null.T
        x_new = self._level_qp(index, M, rhs, None, None, None, x0, Z)
        return x_new, Z @ Vt_null.T

    def _level_qp(
        self,
        index: int,
        M: FloatArray,
        rhs: FloatArray,
        A_I: FloatArray | None,
        l_I: FloatArray | None,
        u_I: FloatArray | None,
        x0: FloatArray,
        Z: FloatArray,
    ) -> FloatArray:
        """QP in ``(y, w)``: min |M y - rhs|^2 + |w|^2, inequalities in force, slack rows."""
        r = Z.shape[1]
        m_I = 0 if A_I is None else A_I.shape[0]
        nz = r + m_I
        H = np.zeros((nz, nz))
        H[:r, :r] = M.T @ M
        g = np.zeros(nz)
        g[:r] = -(M.T @ rhs)
        if m_I:
            H[r:, r:] = self.solver._eye(m_I)
        k = self.k
        C = np.zeros((k + m_I, nz))
        l = np.empty(k + m_I)
        u = np.empty(k + m_I)
        if k:
            Ck = self.C[:k]
            C[:k, :r] = Ck @ Z
            cx0 = Ck @ x0
            np.subtract(self.l_relaxed[:k], cx0, out=l[:k])
            np.subtract(self.u_relaxed[:k], cx0, out=u[:k])
            if self.feasible_point_known:  # keep y = 0 feasible: the QP cannot be infeasible
                np.minimum(l[:k], 0.0, out=l[:k])
                np.maximum(u[:k], 0.0, out=u[:k])
        if m_I:
            assert A_I is not None and l_I is not None and u_I is not None
            C[k:, :r] = A_I @ Z
            C[k:, r:] = -self.solver._eye(m_I)
            l[k:] = l_I
            u[k:] = u_I
        # Double the cost's 1/2 convention: the QP minimises 1/2 z^T H z + g^T z.
        z = self._solve_qp(index, H, g, C, l, u, x0)
        return x0 + Z @ z[:r]

    def _regularize(self, slot: int, x0: FloatArray, Z: FloatArray) -> FloatArray:
        """Final step ``min |x0 + Z y|^2`` (``Z`` orthonormal: ``y = -Z^T x0`` if allowed)."""
        Ztx0 = Z.T @ x0
        x_min = x0 - Z @ Ztx0
        if self._meets_inequalities(x_min):
            return x_min
        r = Z.shape[1]
        k = self.k
        Ck = self.C[:k]
        cx0 = Ck @ x0
        H = self.solver._eye(r)
        l = self.l_relaxed[:k] - cx0
        u = self.u_relaxed[:k] - cx0
        if self.feasible_point_known:
            np.minimum(l, 0.0, out=l)
            np.maximum(u, 0.0, out=u)
        z = self._solve_qp(slot, H, Ztx0, Ck @ Z, l, u, x0)
        return x0 + Z @ z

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
    ) -> FloatArray:
        solver = self.solver
        self.qp_solves += 1
        attempts: list[tuple[str, QPResult]] = []
        for backend, cold in ((solver._backend, False), (solver._backend, True)):
            result = backend.solve(slot, H, g, C, l, u, cold)
            self.iterations += result.iterations
            attempts.append((backend.name + (" cold" if cold else ""), result))
            if self._accept(result, C, l, u):
                self.primary_used = True
                self.feasible_point_known = True
                assert result.z is not None
                return result.z
            self.retried = True
            self.events.append(
                f"slot {slot}: {backend.name}{' cold' if cold else ''} failed ({result.status})"
            )
        if solver._fallback is not None:
            result = solver._fallback.solve(slot, H, g, C, l, u, True)
            self.iterations += result.iterations
            attempts.append((solver._fallback.name, result))
            if self._accept(result, C, l, u):
                self.fallback_used = True
                self.feasible_point_known = True
                self.events.append(f"slot {slot}: solved by fallback {solver._fallback.name}")
                assert result.z is not None
                return result.z
        summary = "; ".join(f"{name}: {res.status}" for name, res in attempts)
        if not self.feasible_point_known and self._meets_inequalities(x0):
            self.feasible_point_known = True
        if not self.feasible_point_known and all(res.infeasible for _, res in attempts):
            raise InfeasibleConstraints(
                f"the hard constraints admit no solution (level {slot}: {summary})"
            )
        raise SolverFailure(f"QP of level {slot} could not be solved ({summary})")

    def _accept(self, result: QPResult, C: FloatArray, l: FloatArray, u: FloatArray) -> bool:
        z = result.z
        if not result.ok or z is None or not np.all(np.isfinite(z)):
            return False
        if C.shape[0] == 0:
            return True
        cz = C @ z
        tol = self.solver.check_tolerance
        low = np.where(np.isfinite(l), l - cz - tol * (1.0 + np.abs(l)), -1.0)
        high = np.where(np.isfinite(u), cz - u - tol * (1.0 + np.abs(u)), -1.0)
        return bool(np.all(low <= 0.0) and np.all(high <= 0.0))

    # ------------------------------------------------------------------ linear algebra
    def _lstsq(self, M: FloatArray, rhs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Minimum-norm ``argmin |M y - rhs|`` and the rows of ``V^T`` spanning ``null(M)``.

        One SVD; singular values ``<= sv_tolerance`` (absolute) count as zero.
        """
        U, s, Vt = np.linalg.svd(M, full_matrices=True)
        rank = int(np.count_nonzero(s > self.solver.sv_tolerance))
        y = Vt[:rank].T @ ((U[:, :rank].T @ rhs) / s[:rank])
        return y, Vt[rank:]

    def _null_space_update(self, M: FloatArray, Z: FloatArray) -> FloatArray:
        _, s, Vt = np.linalg.svd(M, full_matrices=True)
        rank = int(np.count_nonzero(s > self.solver.sv_tolerance))
        return Z @ Vt[rank:].T

    def _least_squares_fix(
        self, A: FloatArray, b: FloatArray, x0: FloatArray, Z: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        y, Vt_null = self._lstsq(A @ Z, b - A @ x0)
        return x0 + Z @ y, Z @ Vt_null.T

    def _push(self, A: FloatArray, lower: FloatArray, upper: FloatArray) -> None:
        keep = np.isfinite(lower) | np.isfinite(upper)
        if not keep.all():
            A, lower, upper = A[keep], lower[keep], upper[keep]
        m = A.shape[0]
        self.C[self.k : self.k + m] = A
        self.l[self.k : self.k + m] = lower
        self.u[self.k : self.k + m] = upper
        tol = self.solver.fix_tolerance
        self.l_relaxed[self.k : self.k + m] = lower - tol * (1.0 + np.abs(lower))
        self.u_relaxed[self.k : self.k + m] = upper + tol * (1.0 + np.abs(upper))
        self.k += m

    def _meets_inequalities(self, x: FloatArray) -> bool:
        k = self.k
        if k == 0:
            return True
        cx = self.C[:k] @ x
        return bool(np.all(cx >= self.l_relaxed[:k]) and np.all(cx <= self.u_relaxed[:k]))
