"""Every compared solver behind one interface: ``solve(problem) -> Outcome``.

Names (``wbqp bench --solver NAME``):

* ``hqp-proxqp-warm`` / ``hqp-proxqp-cold``: :class:`~wbqp.hierarchy.HierarchySolver` with
  ProxSuite, QP objects kept and warm-started tick to tick, or rebuilt every solve (the
  compiled path when numba is installed);
* ``hqp-proxqp-pure``: the warm cascade on the pure-Python path (``compiled=False``), the
  reference of the compiled kernels (:mod:`wbqp.hierarchy.compiled`);
* ``hqp-<backend>``: the same cascade through each installed qpsolvers backend;
* ``daqp-native``: DAQP's hierarchical mode with residual variables (the reference);
* ``projection``: the paper's augmented projection (captured sets and closed loop only);
* ``weighted-proxqp`` / ``weighted-daqp``: one weighted QP (:mod:`.weighted`);
* ``pink``: pink's ``solve_ik`` from the state of an ``ik`` set tick (when pin-pink is
  installed; its time is its whole tick, kinematics included: :mod:`.pink_peer`).

Times are ``time.perf_counter`` around the call a controller makes, except for the
reference, whose arrays are built before its clock starts (only the ``daqp.solve`` call is
timed: the ratio to it is conservative).
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import WbqpError
from ..hierarchy import AugmentedProjection, HierarchySolver, available_backends
from .config import BenchConfig
from .reference import DaqpNativeHierarchy, build_daqp_hierarchy
from .sets import BenchProblem
from .weighted import WeightedQP

FloatArray = NDArray[np.float64]
REFERENCE = "daqp-native"
PURE = "hqp-proxqp-pure"
"""The warm cascade on the pure-Python path (side by side with the compiled one)."""


@dataclass(frozen=True)
class Outcome:
    """One solve: ``x`` (``None`` when the solver failed), wall time and status."""

    x: FloatArray | None
    seconds: float
    status: str


class BenchSolver:
    """Base class: a named solver of :class:`BenchProblem` s.

    Attributes:
        name: The solver's name.
        family: ``"hqp"``, ``"reference"``, ``"projection"`` or ``"weighted"``.
    """

    name = ""
    family = ""

    def reset(self) -> None:
        """Forget warm-start state."""

    def applies(self, problem: BenchProblem) -> bool:
        """Whether the solver can solve this problem."""
        return True

    def solve(self, problem: BenchProblem) -> Outcome:
        """Solve one problem."""
        raise NotImplementedError


class HqpSolver(BenchSolver):
    """The cascade (:class:`HierarchySolver`) with one backend, warm or cold."""

    family = "hqp"

    def __init__(self, name: str, backend: str, warm: bool, compiled: bool | None = None) -> None:
        self.name = name
        self.solver = HierarchySolver(backend, warm_start=warm, compiled=compiled)

    def reset(self) -> None:  # noqa: D102
        self.solver.reset()

    def solve(self, problem: BenchProblem) -> Outcome:  # noqa: D102
        start = time.perf_counter()
        try:
            sol = self.solver.solve(problem.levels, problem.constraints)
        except WbqpError as exc:
            return Outcome(None, time.perf_counter() - start, type(exc).__name__)
        return Outcome(sol.x, time.perf_counter() - start, sol.status)


class ReferenceSolver(BenchSolver):
    """DAQP's hierarchical mode with residual variables (arrays built outside the clock)."""

    name = REFERENCE
    family = "reference"

    def __init__(self) -> None:
        self.daqp = DaqpNativeHierarchy()

    def solve(self, problem: BenchProblem) -> Outcome:  # noqa: D102
        data = build_daqp_hierarchy(problem.levels, problem.constraints)
        x, seconds, flag = self.daqp.solve_data(data, problem.n)
        if flag <= 0 or not np.all(np.isfinite(x)):
            return Outcome(None, seconds, f"exitflag {flag}")
        return Outcome(x, seconds, f"exitflag {flag}")


class ProjectionSolver(BenchSolver):
    """The augmented projection (eqs. 14, 21) on the stack's projection inputs, all rho = 1."""

    name = "projection"
    family = "projection"

    def __init__(self) -> None:
        self.law = AugmentedProjection()

    def applies(self, problem: BenchProblem) -> bool:  # noqa: D102
        return problem.projection is not None

    def solve(self, problem: BenchProblem) -> Outcome:  # noqa: D102
        p = problem.projection
        start = time.perf_counter()
        x = self.law.compute(p.J, p.rhs, p.tasks, p.gradient, problem.k_grad).x
        return Outcome(x, time.perf_counter() - start, "projection")


class WeightedSolver(BenchSolver):
    """One weighted QP (:class:`~.weighted.WeightedQP`)."""

    family = "weighted"

    def __init__(self, backend: str, config: BenchConfig) -> None:
        self.qp = WeightedQP(backend, config.top_weight, config.weight_ratio)
        self.name = self.qp.name

    def reset(self) -> None:  # noqa: D102
        self.qp.reset()

    def solve(self, problem: BenchProblem) -> Outcome:  # noqa: D102
        start = time.perf_counter()
        try:
            sol = self.qp.solve(problem.levels, problem.constraints)
        except WbqpError as exc:
            return Outcome(None, time.perf_counter() - start, type(exc).__name__)
        return Outcome(sol.x, time.perf_counter() - start, "solved")


class PinkSolver(BenchSolver):
    """pink's weighted IK from the configuration and targets of an ``ik`` tick."""

    name = "pink"
    family = "weighted"

    def __init__(self) -> None:
        from .ik_set import make_pink

        self.pink = make_pink()

    def applies(self, problem: BenchProblem) -> bool:  # noqa: D102
        return problem.ik is not None

    def solve(self, problem: BenchProblem) -> Outcome:  # noqa: D102
        start = time.perf_counter()
        try:
            v = self.pink.velocity(problem.ik.q, problem.ik.targets)
        except WbqpError as exc:
            return Outcome(None, time.perf_counter() - start, type(exc).__name__)
        return Outcome(v, time.perf_counter() - start, "solved")


def _has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def solver_names() -> list[str]:
    """Every solver that can run here, the reference first."""
    names = [REFERENCE] if _has("daqp") else []
    names += ["hqp-proxqp-warm", "hqp-proxqp-cold"]
    if _has("numba"):  # else the warm solver is the pure path already
        names.append(PURE)
    names += [f"hqp-{b}" for b in available_backends() if b != "proxqp"]
    names += ["projection", "weighted-proxqp"]
    if _has("daqp"):
        names.append("weighted-daqp")
    if _has("pink"):
        names.append("pink")
    return names


def make_solver(name: str, config: BenchConfig) -> BenchSolver:
    """The solver called ``name`` (see the module docstring).

    Raises:
        ValueError: on an unknown name (the message lists the known ones).
    """
    if name == REFERENCE:
        return ReferenceSolver()
    if name in ("hqp-proxqp-warm", "hqp-proxqp-cold"):
        return HqpSolver(name, "proxqp", warm=name.endswith("warm"))
    if name == PURE:
        return HqpSolver(name, "proxqp", warm=True, compiled=False)
    if name.startswith("hqp-") and name[4:] in available_backends():
        return HqpSolver(name, name[4:], warm=True)
    if name == "projection":
        return ProjectionSolver()
    if name.startswith("weighted-"):
        return WeightedSolver(name[len("weighted-") :], config)
    if name == "pink" and _has("pink"):
        return PinkSolver()
    raise ValueError(f"unknown solver {name!r} (known: {', '.join(solver_names())})")


def closed_loop_solver(name: str, config: BenchConfig) -> tuple[str, str, Any]:
    """How to run ``name`` in the controller: ``(solver, backend, replacement)``.

    ``replacement`` is ``None`` or an object with ``solve(levels, constraints) ->
    Solution`` and ``reset()`` that takes the place of the controller's hierarchy solver.

    Raises:
        ValueError: on an unknown name.
    """
    if name == "projection":
        return "projection", "proxqp", None
    if name == "hqp-proxqp-warm":
        return "hqp", "proxqp", None
    if name == "hqp-proxqp-cold":
        return "hqp", "proxqp", HierarchySolver("proxqp", warm_start=False)
    if name == PURE:
        return "hqp", "proxqp", HierarchySolver("proxqp", compiled=False)
    if name.startswith("hqp-") and name[4:] in available_backends():
        return "hqp", name[4:], None
    if name == REFERENCE:
        return "hqp", "proxqp", DaqpNativeHierarchy()
    if name.startswith("weighted-"):
        return "hqp", "proxqp", WeightedQP(name[9:], config.top_weight, config.weight_ratio)
    raise ValueError(f"unknown solver {name!r} (known: {', '.join(solver_names())})")
