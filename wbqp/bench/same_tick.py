"""DAQP's native hierarchy on the very levels a closed loop's ticks solve, between its ticks.

The whole-tick targets compare a stage-1 tick with DAQP's solve of *the same tick's levels*.
:class:`SameTickReference` keeps the levels of every ``TaskStack.solver_levels`` call of a
controller (a reference, no copy: one call per Euler tick, four with RK4, one more after a
retry) and, when :meth:`~SameTickReference.solve_kept` is called between ticks (outside the
tick's clock), solves each with the reference (:class:`~.reference.DaqpNativeHierarchy`;
only its ``daqp.solve`` calls are timed, as in the sets) and counts their sum as the tick's
reference time. Both measurements so alternate tick by tick on one core: a change of the
machine's load falls on both (each also runs after the other has used the caches). The
wrapper that keeps the levels is one Python call inside the tick's clock.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .metrics import time_stats
from .reference import DaqpNativeHierarchy, build_daqp_hierarchy


class SameTickReference:
    """The reference's solve time on every tick's levels of one controller.

    Args:
        controller: A controller of the hierarchy (its stack's ``solver_levels`` is wrapped
            until :meth:`close`: each call's result is kept for :meth:`solve_kept`).

    Attributes:
        seconds: Per tick the reference solved, the sum of its ``daqp.solve`` times.
        failed: Ticks with a level set the reference did not solve (exitflag <= 0 or a
            non-finite ``x``), left out of :attr:`seconds`.
    """

    def __init__(self, controller: Any) -> None:
        self._daqp = DaqpNativeHierarchy()
        self._kept: list[tuple[Any, Any]] = []
        self.seconds: list[float] = []
        self.failed = 0
        self._stack = stack = controller.stack
        self._shadowed = stack.__dict__.get("solver_levels")  # another wrapper, if any
        levels_of = stack.solver_levels

        def keeping(grasp: Any, state: Any) -> Any:
            out = levels_of(grasp, state)
            self._kept.append(out)
            return out

        stack.solver_levels = keeping

    def solve_kept(self, *_args: Any) -> None:
        """Solve the levels kept since the last call, as one tick (call it between ticks)."""
        kept, self._kept = self._kept, []
        if not kept:
            return
        total = 0.0
        for levels, hard in kept:
            n = levels[0].n if levels else hard[0].n
            x, elapsed, flag = self._daqp.solve_data(build_daqp_hierarchy(levels, hard), n)
            if flag <= 0 or not np.isfinite(x).all():
                self.failed += 1
                return
            total += elapsed
        self.seconds.append(total)

    def close(self) -> None:
        """Give the stack back its ``solver_levels`` (and drop the kept levels)."""
        if self._shadowed is None:
            self._stack.__dict__.pop("solver_levels", None)
        else:
            self._stack.solver_levels = self._shadowed
        self._kept = []

    def summary(self) -> dict[str, Any]:
        """Time statistics of the solved ticks (:func:`~.metrics.time_stats`), with counts."""
        return {**time_stats(self.seconds), "solved": len(self.seconds), "failed": self.failed}
