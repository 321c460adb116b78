"""QP backends of the cascade: ProxSuite (native, warm-started) and qpsolvers' solvers.

Every backend solves the same small problem, one per level of the cascade::

    minimise    1/2 z^T H z + g^T z
    subject to  l <= C z <= u          (entries of l, u may be -inf / +inf)

and reports whether it produced a usable ``z``. The cascade (:mod:`.cascade`) decides on
retries and fallbacks. ``slot`` identifies the level, so that a stateful backend can keep
one solver object per level and warm-start it from the previous call.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..errors import UnknownBackend

FloatArray = NDArray[np.float64]

QPSOLVERS_BACKENDS: tuple[str, ...] = ("daqp", "quadprog", "piqp", "osqp", "clarabel")
"""Backends reached through qpsolvers, in the order tried as a fallback
(``osqp`` is never chosen as a fallback: ADMM is too inaccurate for a strict cascade)."""

_FALLBACK_ORDER: tuple[str, ...] = ("daqp", "clarabel", "piqp", "quadprog")

# High-accuracy defaults: a strict cascade fixes each level's optimum for the next ones, so
# a loose tolerance at level k shows up as a violation at level k + 1.
_QPSOLVERS_DEFAULTS: dict[str, dict[str, Any]] = {
    "daqp": {"primal_tol": 1e-10, "dual_tol": 1e-12},
    "quadprog": {},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-12},
    "osqp": {
        "eps_abs": 1e-10,
        "eps_rel": 1e-10,
        "polishing": True,
        "max_iter": 200_000,
        "verbose": False,
    },
    "clarabel": {
        "tol_gap_abs": 1e-11,
        "tol_gap_rel": 1e-11,
        "tol_feas": 1e-11,
        "verbose": False,
    },
}

# Hessian shift per backend: quadprog needs a positive definite H (the cascade's level
# Hessians are only semidefinite); the others handle semidefinite H themselves.
_QPSOLVERS_SHIFT: dict[str, float] = {"quadprog": 1e-11}

# Solvers that take sparse (CSC) matrices: given dense ones, qpsolvers converts them on
# every call and warns (SparseConversionWarning); the backend converts them itself.
_SPARSE_SOLVERS: frozenset[str] = frozenset({"osqp", "clarabel"})


@dataclass
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        z: The primal solution, or None when the backend gave nothing usable.
        ok: The backend reports success (the cascade still checks ``z`` itself).
        infeasible: The backend reports the problem primal infeasible.
        iterations: Iterations the backend reports (0 when it does not say).
        status: The backend's own status text.
        duals: Multipliers of the rows ``C`` when the backend gives them (any sign
            convention; the cascade only uses their magnitude), else None.
    """

    z: FloatArray | None
    ok: bool
    infeasible: bool
    iterations: int
    status: str
    duals: FloatArray | None = None


class QPBackend(Protocol):
    """What the cascade needs from a QP backend."""

    name: str

    def solve(
        self,
        slot: int,
        H: FloatArray,
        g: FloatArray,
        C: FloatArray,
        l: FloatArray,
        u: FloatArray,
        cold: bool,
        feasible: bool = False,
    ) -> QPResult:
        """Solve one level's QP; ``cold`` discards any warm-start state for ``slot``.

        ``feasible`` tells the backend that ``z = 0`` is known to be feasible, so that an
        infeasibility verdict can only be spurious (ProxSuite then tightens its test).
        """
        ...

    def reset(self) -> None:
        """Forget every warm-start state."""
        ...


def _proxsuite_installed() -> bool:
    return importlib.util.find_spec("proxsuite") is not None


def _qpsolvers_installed() -> tuple[str, ...]:
    if importlib.util.find_spec("qpsolvers") is None:
        return ()
    import qpsolvers

    installed = set(qpsolvers.available_solvers)
    return tuple(name for name in QPSOLVERS_BACKENDS if name in installed)


def available_backends() -> list[str]:
    """Names accepted by ``backend=``: ``"proxqp"`` (native) first, then qpsolvers' ones.

    Only installed solvers are listed; ``"proxqp"`` needs ``proxsuite``, the others need
    ``qpsolvers`` and the solver package itself.
    """
    names = ["proxqp"] if _proxsuite_installed() else []
    return names + list(_qpsolvers_installed())


def default_fallback(primary: str) -> str | None:
    """The first installed backend of daqp, clarabel, piqp, quadprog that is not ``primary``."""
    installed = _qpsolvers_installed()
    for name in _FALLBACK_ORDER:
        if name != primary and name in installed:
            return name
    return None


def make_backend(name: str, settings: dict[str, Any] | None = None) -> QPBackend:
    """Build the backend called ``name`` with solver ``settings`` (backend-specific keys).

    Raises:
        UnknownBackend: if ``name`` is not installed or not supported; lists the available.
    """
    settings = dict(settings or {})
    if name == "proxqp" and _proxsuite_installed():
        return ProxQPBackend(**settings)
    if name in _qpsolvers_installed():
        return QpsolversBackend(name, **settings)
    raise UnknownBackend(name, available_backends())


class ProxQPBackend:
    """ProxSuite dense QPs, one ``proxsuite.proxqp.dense.QP`` per slot (level).

    A slot's QP is created and initialised on its first use, then updated in place with
    ``qp.update(...)`` and warm-started with ``InitialGuess.WARM_START_WITH_PREVIOUS_RESULT``
    while its sizes stay the same; it is rebuilt when they change or when a cold solve is
    asked for. Explicit warm starts ``qp.solve(x, y, z)`` are never used (they break with
    box constraints in ProxSuite 0.8).

    Args:
        eps_abs: Absolute tolerance. Inside a cascade it must be tight (~1e-10), or the
            next level inherits the round-off as infeasibility.
        eps_rel: Relative tolerance.
        max_iter: Iteration limit of a cold solve (a solve that hits its limit is retried
            cold, then handed to the fallback backend).
        warm_max_iter: Iteration budget of a warm-started solve (outer iterations, and inner
            ones per outer iteration). A warm start after an active-set change can crawl
            (ProxSuite keeps the previous penalty parameters); past the budget the solve
            reports ``MAX_ITER_REACHED`` and the cascade retries it cold (noted in
            :attr:`Solution.events`).
        **settings: Further ``qp.settings`` attributes (e.g. ``check_duality_gap=True``).
    """

    name = "proxqp"

    def __init__(
        self,
        eps_abs: float = 1e-10,
        eps_rel: float = 0.0,
        max_iter: int = 500,
        warm_max_iter: int = 100,
        **settings: Any,
    ) -> None:
        import proxsuite

        self._warm_max_iter = int(warm_max_iter)
        self._proxqp = proxsuite.proxqp
        self._settings: dict[str, Any] = {
            "eps_abs": eps_abs,
            "eps_rel": eps_rel,
            "max_iter": max_iter,
            "verbose": False,
            **settings,
        }
        self._qps: dict[int, tuple[Any, tuple[int, int]]] = {}
        # ProxSuite's infeasibility test: its default, and a far stricter one used when
        # z = 0 is known to be feasible (its PRIMAL_INFEASIBLE on degenerate problems is
        # then always spurious, and costs a cold retry).
        self._eps_primal_inf = float(self._settings.pop("eps_primal_inf", 1e-4))
        self._eps_primal_inf_known = 1e-8
        self._solved = self._proxqp.QPSolverOutput.PROXQP_SOLVED
        self._infeasible = self._proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE

    def reset(self) -> None:
        """Drop every QP object; the next solve of each slot is cold."""
        self._qps.clear()

    def solve(
        self,
        slot: int,
        H: FloatArray,
        g: FloatArray,
        C: FloatArray,
        l: FloatArray,
        u: FloatArray,
        cold: bool,
        feasible: bool = False,
    ) -> QPResult:
        """Solve with the slot's QP object (see the class docstring)."""
        key = (H.shape[0], C.shape[0])
        entry = self._qps.get(slot)
        if cold or entry is None or entry[1] != key:
            qp = self._proxqp.dense.QP(key[0], 0, key[1])
            for attr, value in self._settings.items():
                setattr(qp.settings, attr, value)
            qp.settings.initial_guess = self._proxqp.InitialGuess.NO_INITIAL_GUESS
            qp.settings.eps_primal_inf = (
                self._eps_primal_inf_known if feasible else self._eps_primal_inf
            )
            if key[1]:
                qp.init(H, g, None, None, C, l, u)
            else:
                qp.init(H, g)
            qp.solve()
            qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.settings.max_iter = self._warm_max_iter
            qp.settings.max_iter_in = min(int(qp.settings.max_iter_in), self._warm_max_iter)
            self._qps[slot] = (qp, key)
        else:
            qp = entry[0]
            qp.settings.eps_primal_inf = (
                self._eps_primal_inf_known if feasible else self._eps_primal_inf
            )
            if key[1]:
                qp.update(H=H, g=g, C=C, l=l, u=u)
            else:
                qp.update(H=H, g=g)
            qp.solve()
        info = qp.results.info
        status = info.status
        ok = status == self._solved
        return QPResult(
            z=qp.results.x.copy() if ok else None,
            ok=ok,
            infeasible=status == self._infeasible,
            iterations=int(info.iter),
            status=str(status).rsplit(".", 1)[-1],
            duals=qp.results.z.copy() if ok and key[1] else None,
        )


class QpsolversBackend:
    """One solver reached through ``qpsolvers.solve_problem`` (stateless, no warm start).

    The two-sided rows ``l <= C z <= u`` become ``G z <= h`` (the finite sides only).

    Args:
        name: A qpsolvers solver name (one of :data:`QPSOLVERS_BACKENDS`).
        hessian_shift: Added to the diagonal of ``H``; defaults to 1e-11 for quadprog
            (which needs a positive definite Hessian) and 0 otherwise.
        **settings: Solver settings passed to qpsolvers (they override the high-accuracy
            defaults, e.g. ``eps_abs`` for piqp/osqp, ``primal_tol`` for daqp).
    """

    def __init__(self, name: str, hessian_shift: float | None = None, **settings: Any) -> None:
        import qpsolvers

        self._qpsolvers = qpsolvers
        self.name = name
        self._shift = _QPSOLVERS_SHIFT.get(name, 0.0) if hessian_shift is None else hessian_shift
        self._settings = {**_QPSOLVERS_DEFAULTS.get(name, {}), **settings}

    def reset(self) -> None:
        """Nothing to forget: the backend is stateless."""

    def solve(
        self,
        slot: int,
        H: FloatArray,
        g: FloatArray,
        C: FloatArray,
        l: FloatArray,
        u: FloatArray,
        cold: bool,
        feasible: bool = False,
    ) -> QPResult:
        """Solve through qpsolvers (``slot``, ``cold`` and ``feasible`` are ignored)."""
        P = H + self._shift * np.eye(H.shape[0]) if self._shift else H
        up = np.isfinite(u)
        lo = np.isfinite(l)
        G = np.concatenate([C[up], -C[lo]]) if C.shape[0] else None
        h = np.concatenate([u[up], -l[lo]]) if C.shape[0] else None
        if G is not None and G.shape[0] == 0:
            G = h = None
        if self.name in _SPARSE_SOLVERS:
            from scipy import sparse

            P = sparse.csc_matrix(P)
            G = sparse.csc_matrix(G) if G is not None else None
        problem = self._qpsolvers.Problem(P, g, G, h)
        try:
            # osqp prints "Polishing not needed ..." to Python's stdout even when not verbose
            with contextlib.redirect_stdout(io.StringIO()):
                result = self._qpsolvers.solve_problem(problem, solver=self.name, **self._settings)
        except Exception as exc:  # a backend crash is a failed attempt, not a user error
            return QPResult(None, False, False, 0, f"exception: {exc}")
        found = bool(result.found) and result.x is not None
        extras = result.extras if isinstance(result.extras, dict) else {}
        iterations = extras.get("iter", extras.get("iterations", 0))
        try:
            iterations = int(iterations)
        except (TypeError, ValueError):
            iterations = 0
        return QPResult(
            z=np.asarray(result.x, dtype=np.float64) if found else None,
            ok=found,
            infeasible=not found,
            iterations=iterations,
            status="found" if found else "not found",
        )
