"""Results of the external solvers as :class:`~wbqp.hierarchy.Solution` (closed-loop use)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..hierarchy import Level, Solution

FloatArray = NDArray[np.float64]
MET_TOLERANCE = 1e-6
"""A level counts as met when its violation norm is below this (as HierarchySolver's)."""


def as_levels(constraints: Level | Sequence[Level] | None) -> list[Level]:
    """The hard rows as a list of levels."""
    if constraints is None:
        return []
    if isinstance(constraints, Level):
        return [constraints]
    return list(constraints)


def hard_violation(constraints: Sequence[Level], x: FloatArray) -> float:
    """Largest violation of a hard row by ``x`` (0 when every row holds)."""
    worst = 0.0
    for c in constraints:
        if c.m:
            worst = max(worst, float(c.violation(x).max()))
    return worst


def make_solution(
    x: FloatArray,
    levels: Sequence[Level],
    constraints: Sequence[Level],
    elapsed_s: float,
    backend: str,
    status: str = "solved",
) -> Solution:
    """A :class:`Solution` for ``x`` (violations evaluated here, no iteration counts)."""
    violations = np.array([lv.violation_norm(x) for lv in levels])
    return Solution(
        x=x,
        violations=violations,
        met=violations <= MET_TOLERANCE,
        constraint_violation=hard_violation(constraints, x),
        status=status,
        iterations=0,
        solve_time=elapsed_s,
        backend=backend,
        backends_used=(backend,),
        retried=False,
        fallback=False,
        qp_solves=1,
        level_names=tuple(lv.name for lv in levels),
    )
