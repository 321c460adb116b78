"""The options a hierarchy solver accepts: its own, and each QP backend's settings.

:class:`~wbqp.hierarchy.HierarchySolver` (and :func:`~wbqp.hierarchy.solve`) take their own
keyword options plus the settings of the chosen backend; a name that is neither is refused
(:class:`~wbqp.errors.InvalidInput` listing the known names) instead of being ignored or
failing deep inside a solve. The backend settings are read from the installed solvers
themselves (ProxSuite's ``Settings`` attributes, DAQP's ``solve`` parameters, PIQP's,
OSQP's and Clarabel's settings objects), so they follow the installed versions.
"""

from __future__ import annotations

import functools
import inspect
from typing import Any

from .._validate import Field

SOLVER_OPTIONS: dict[str, Field] = {
    "regularization": Field("number", minimum=0.0),
    "fallback": Field("string"),  # or None; the name is checked against the backends
    "met_tolerance": Field("number", minimum=0.0),
    "sv_tolerance": Field("number", minimum=0.0),
    "fix_tolerance": Field("number", minimum=0.0),
    "check_tolerance": Field("number", minimum=0.0),
    "warm_start": Field("boolean"),
    "active_set": Field("boolean"),
    "active_set_steps": Field("integer", minimum=0),
    "fast_path": Field("boolean"),
    "compiled": Field("boolean"),  # or None: on when numba is installed
}
"""The options of :class:`~wbqp.hierarchy.HierarchySolver` itself, besides ``backend``."""

# Options of wbqp's own backend wrappers (wbqp.hierarchy.backends).
_PROXQP_WRAPPER = ("eps_abs", "eps_rel", "max_iter", "warm_max_iter", "eps_primal_inf")
_QPSOLVERS_WRAPPER = ("hessian_shift",)
# Set by the cascade or by qpsolvers from the problem: not settings a user may pass.
_DAQP_PROBLEM = ("H", "f", "A", "bupper", "blower", "sense", "primal_start", "dual_start")


def backend_settings(backend: str) -> tuple[str, ...] | None:
    """The setting names ``backend`` accepts (None: unknown here, so not checked)."""
    return _backend_settings(backend)


@functools.cache
def _backend_settings(backend: str) -> tuple[str, ...] | None:
    try:
        if backend == "proxqp":
            import proxsuite

            return _names(proxsuite.proxqp.Settings(), _PROXQP_WRAPPER)
        if backend == "daqp":
            import daqp

            parameters = inspect.signature(daqp.solve).parameters
            names = [p for p in parameters if p not in _DAQP_PROBLEM]
            return tuple(sorted({*names, *_QPSOLVERS_WRAPPER, "verbose"}))
        if backend == "quadprog":
            return tuple(sorted({*_QPSOLVERS_WRAPPER, "verbose"}))
        if backend == "piqp":
            import piqp

            return _names(piqp.DenseSolver().settings, (*_QPSOLVERS_WRAPPER, "backend"))
        if backend == "osqp":
            import osqp

            # osqp.OSQP.update_settings also takes these, and the deprecated old names
            extra = ("rho", "solver_type", "cg_preconditioner", "polish", "warm_start")
            settings = osqp.OSQP().ext.OSQPSettings()
            return _names(settings, (*_QPSOLVERS_WRAPPER, *extra, "raise_error"))
        if backend == "clarabel":
            import clarabel

            return _names(clarabel.DefaultSettings(), _QPSOLVERS_WRAPPER)
    except (ImportError, TypeError, ValueError, AttributeError):  # pragma: no cover
        return None  # a version that does not expose its settings: not checked
    return None


def _names(settings: Any, extra: tuple[str, ...]) -> tuple[str, ...]:
    public = [n for n in dir(settings) if not n.startswith("_") and n != "default"]
    return tuple(sorted({*public, *extra, "verbose"}))
