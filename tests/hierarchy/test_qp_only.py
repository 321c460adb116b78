"""The QP-only cascade (``HierarchySolver(active_set=False)``) on the planar exchange.

Every level goes through a ProxSuite QP; the rows that bind at a level's optimum (rows in
force with a positive multiplier, level rows held violated) must still be fixed for the
levels below it, or those are left a feasible set without interior (it reported level 2
infeasible from the first tick). Each level must be optimal given the ones above it: the
lexicographic gaps against DAQP's native hierarchy and against the active-set path stay
below 1e-8.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.hierarchy import HierarchySolver

daqp = pytest.importorskip("daqp")


def _lexicographic_gaps(ours: np.ndarray, reference: np.ndarray) -> list[float]:
    """Per level ``(v - v_ref) / max(1, v_ref)`` up to the first level that differs by 1e-10
    (the levels below it are not comparable: a better level buys the next ones)."""
    gaps = []
    for a, b in zip(ours, reference):
        gap = (a - b) / max(1.0, b)
        gaps.append(gap)
        if abs(gap) > 1e-10:
            break
    return gaps


def test_qp_only_levels_are_optimal_on_the_planar_exchange(real_set) -> None:
    from wbqp.bench.reference import DaqpNativeHierarchy

    qp_only = HierarchySolver(active_set=False)
    active = HierarchySolver(compiled=False)
    reference = DaqpNativeHierarchy()
    worst_daqp = worst_active = 0.0
    conflicts = 0
    for problem in real_set.problems:  # in stream order, as a controller calls it
        levels, hard = problem.levels, problem.constraints
        sol = qp_only.solve(levels, hard)
        assert sol.qp_solves >= 1 and sol.closed_form_solves == 0  # QPs only
        assert sol.constraint_violation <= 1e-8
        best = active.solve(levels, hard)
        worst_active = max(worst_active, *_lexicographic_gaps(sol.violations, best.violations))
        ref = reference.solve(levels, hard)
        worst_daqp = max(worst_daqp, *_lexicographic_gaps(sol.violations, ref.violations))
        conflicts += bool(best.violations[1] > 1e-3)  # the force residual cannot be met
    assert conflicts >= 3  # levels in conflict, where the binding rows matter
    assert worst_daqp <= 1e-8
    assert worst_active <= 1e-8
