r"""The external reference: DAQP's native hierarchical mode, exact through residual variables.

DAQP's hierarchical mode (``break_points``) minimises, level after level, the squared slack
of each level's rows *after normalising every row*; on rows of different norms that is not
the least-squares violation the cascade minimises (docs/math.md). Giving each level ``k`` its
own residual variables ``r_k`` makes the comparison exact: on ``[x; r_1; ...; r_p]`` the
rows ``l_k <= A_k x - r_k <= u_k`` (and the hard rows) form the first, hard level, then
level ``k`` is ``r_k = 0``. Those are unit rows, so the normalisation changes nothing and
level ``k`` minimises ``|r_k|^2 = |v_k(x)|^2`` exactly over the optima of the levels above.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import SolverFailure
from ..hierarchy import Level, Solution
from .adapter import as_levels, make_solution

FloatArray = NDArray[np.float64]
DAQP_INFINITY = 1e30
"""DAQP reads bounds beyond this as infinite."""
PRIMAL_TOLERANCE = 1e-9
"""DAQP's ``primal_tol`` for the reference (its default 1e-6 leaves ~1e-7 level residuals)."""

DaqpData = tuple[FloatArray, FloatArray, FloatArray, NDArray[np.int32], NDArray[np.int32]]


def build_daqp_hierarchy(levels: Sequence[Level], constraints: Sequence[Level]) -> DaqpData:
    """DAQP's arrays ``(A, bupper, blower, sense, break_points)`` with residual variables.

    Args:
        levels: Levels, highest priority first (empty levels are skipped).
        constraints: Hard rows.

    Returns:
        The arguments of ``daqp.solve(None, None, A, bupper, blower, sense,
        break_points=...)``; the first ``n`` entries of its ``x`` are the solution.
    """
    kept = [lv for lv in levels if lv.m]
    n = levels[0].n if levels else constraints[0].n
    R = sum(lv.m for lv in kept)
    N = n + R
    rows: list[FloatArray] = []
    lower: list[FloatArray] = []
    upper: list[FloatArray] = []
    for c in constraints:
        rows.append(np.hstack([c.A, np.zeros((c.m, R))]))
        lower.append(c.lower)
        upper.append(c.upper)
    offset = 0
    for lv in kept:
        block = np.zeros((lv.m, R))
        block[:, offset : offset + lv.m] = -np.eye(lv.m)
        rows.append(np.hstack([lv.A, block]))
        lower.append(lv.lower)
        upper.append(lv.upper)
        offset += lv.m
    sizes = [sum(r.shape[0] for r in rows)]
    offset = 0
    for lv in kept:
        unit = np.zeros((lv.m, N))
        unit[:, n + offset : n + offset + lv.m] = np.eye(lv.m)
        rows.append(unit)
        lower.append(np.zeros(lv.m))
        upper.append(np.zeros(lv.m))
        sizes.append(lv.m)
        offset += lv.m
    A = np.ascontiguousarray(np.vstack(rows))
    bl = np.clip(np.concatenate(lower), -DAQP_INFINITY, DAQP_INFINITY)
    bu = np.clip(np.concatenate(upper), -DAQP_INFINITY, DAQP_INFINITY)
    sense = np.zeros(A.shape[0], dtype=np.int32)
    breaks = np.cumsum(sizes).astype(np.int32)
    return A, bu, bl, sense, breaks


class DaqpNativeHierarchy:
    """DAQP's hierarchical mode with residual variables, as a hierarchy solver.

    :meth:`solve_data` times only the ``daqp.solve`` call (the arrays are built before);
    :meth:`solve` (what a controller calls) builds and solves, and reports both.

    Raises:
        ImportError: if ``daqp`` is not installed.
    """

    name = "daqp-native"

    def __init__(self) -> None:
        import daqp

        self._daqp: Any = daqp

    def reset(self) -> None:
        """Nothing to forget (DAQP's hierarchical mode is cold)."""

    def solve_data(self, data: DaqpData, n: int) -> tuple[FloatArray, float, int]:
        """Solve prepared arrays; returns ``(x, seconds of the daqp call, exitflag)``."""
        A, bu, bl, sense, breaks = data
        start = time.perf_counter()
        x, _, flag, _ = self._daqp.solve(
            None, None, A, bu, bl, sense, break_points=breaks, primal_tol=PRIMAL_TOLERANCE
        )
        elapsed = time.perf_counter() - start
        return np.array(x[:n], dtype=np.float64), elapsed, int(flag)

    def solve(
        self, levels: Sequence[Level], constraints: Level | Sequence[Level] | None = None
    ) -> Solution:
        """Solve the hierarchy (build + solve, timed together).

        Raises:
            SolverFailure: when DAQP reports a failure (exitflag <= 0) or a non-finite x.
        """
        hard = as_levels(constraints)
        start = time.perf_counter()
        data = build_daqp_hierarchy(levels, hard)
        x, _, flag = self.solve_data(data, levels[0].n)
        elapsed = time.perf_counter() - start
        if flag <= 0 or not np.all(np.isfinite(x)):
            raise SolverFailure(f"DAQP's hierarchical mode failed (exitflag {flag})")
        return make_solution(x, levels, hard, elapsed, self.name)
