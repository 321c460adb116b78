"""DAQP's native hierarchy on the very levels a closed loop's ticks solve, between its ticks.

The whole-tick targets compare a stage-1 tick with DAQP's solve of *the same tick's levels*.
:class:`SameTickReference` keeps the levels each ``TaskStack.solver_levels`` call of a
controller returns (a reference, no copy) and, when :meth:`~SameTickReference.solve_kept`
is called between ticks (outside the tick's clock), solves them with the reference
(:class:`~.reference.DaqpNativeHierarchy`; only its ``daqp.solve`` call is timed, as in the
sets). Both measurements so alternate tick by tick on one core: a change of the machine's
load falls on both.
"""

from __future__ import annotations

from typing import Any

from .metrics import time_stats
from .reference import DaqpNativeHierarchy, build_daqp_hierarchy


class SameTickReference:
    """The reference's solve time on every tick's levels of one controller.

    Args:
        controller: A controller of the hierarchy (its stack's ``solver_levels`` is wrapped:
            each call's result is kept for :meth:`solve_kept`).

    Attributes:
        seconds: The reference's ``daqp.solve`` time per solved tick.
        failed: Ticks the reference did not solve (exitflag <= 0), left out of the times.
    """

    def __init__(self, controller: Any) -> None:
        self._daqp = DaqpNativeHierarchy()
        self._kept: tuple[Any, Any] | None = None
        self.seconds: list[float] = []
        self.failed = 0
        stack = controller.stack
        levels_of = stack.solver_levels

        def keeping(grasp: Any, state: Any) -> Any:
            out = levels_of(grasp, state)
            self._kept = out
            return out

        stack.solver_levels = keeping

    def solve_kept(self, *_args: Any) -> None:
        """Solve the levels of the last tick, once (call it between ticks; any arguments)."""
        if self._kept is None:
            return
        levels, hard = self._kept
        self._kept = None
        n = levels[0].n if levels else hard[0].n
        _, elapsed, flag = self._daqp.solve_data(build_daqp_hierarchy(levels, hard), n)
        if flag > 0:
            self.seconds.append(elapsed)
        else:
            self.failed += 1

    def summary(self) -> dict[str, Any]:
        """Time statistics of the solved ticks (:func:`~.metrics.time_stats`) and ``failed``."""
        return {**time_stats(self.seconds), "solved": len(self.seconds), "failed": self.failed}
