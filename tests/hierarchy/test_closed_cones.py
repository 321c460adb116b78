"""Hard rows that close a cone in the remaining basis are fixed as equalities.

``x_0 <= 1``, ``x_1 <= 1`` (hard) and the level ``x_0 + x_1 + eps x_2 = 2`` put both rows at
their bound; in the level's null space the two rows are opposite up to ``eps / sqrt 2``
(below the singular-value cutoff), a slab as thick as round-off. A later level pulling
``x_2`` down asks for both rows at once: held together they are dependent (the closed forms
reject the set), holding one leaves the other ``eps`` off its bound (outside
``HARD_TOLERANCE``). Before ``cascade._Run._close_slabs`` the level went to the QP, whose
detected set failed the same way, and DAQP's polish was recorded as an event (as on Alex's
hand-over at t = 1.47 s, two finger joints at their rate limit).
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.hierarchy import HierarchySolver, Level, compiled
from wbqp.hierarchy.cascade import HARD_TOLERANCE

NUMBA = pytest.mark.skipif(not compiled.AVAILABLE, reason="needs numba")
PATHS = [False, pytest.param(True, marks=NUMBA)]
EPS = 1e-10


def _problem(eps: float) -> tuple[list[Level], Level]:
    hard = Level(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), [-5.0, -5.0], [1.0, 1.0])
    levels = [
        Level(np.array([[1.0, 1.0, eps]]), [2.0], [2.0], name="pair at the bounds"),
        Level(np.array([[0.0, 0.0, 1.0], [1.0, -1.0, 0.0]]), [-1.0, 1.0], [-1.0, 1.0]),
    ]
    return levels, hard


@pytest.mark.parametrize("compiled_path", PATHS)
def test_closed_slab_is_fixed_without_events(compiled_path: bool) -> None:
    levels, hard = _problem(EPS)
    solver = HierarchySolver(compiled=compiled_path)
    for _ in range(3):  # cold, then warm (stored sets)
        sol = solver.solve(levels, hard)
        assert not sol.events, sol.events
        assert sol.qp_solves == 0
        x = sol.x
        ax = hard.A @ x
        assert float(np.max(ax - hard.upper)) <= HARD_TOLERANCE * 2.0
        # level 1 met to the size of the coupling the cutoff ignores; level 2 reached in x_2
        assert abs(float(levels[0].A[0] @ x) - 2.0) <= 2.0 * EPS
        assert abs(x[2] + 1.0) <= 1e-9
        np.testing.assert_allclose(x[:2], [1.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("compiled_path", PATHS)
def test_open_wedge_is_kept(compiled_path: bool) -> None:
    """A coupling above the cutoff is a real wedge: level 2 then keeps ``x_2 >= 0``."""
    levels, hard = _problem(1e-3)
    sol = HierarchySolver(compiled=compiled_path).solve(levels, hard)
    assert not sol.events, sol.events
    assert float(np.max(hard.A @ sol.x - hard.upper)) <= HARD_TOLERANCE * 2.0
    assert abs(float(levels[0].A[0] @ sol.x) - 2.0) <= 1e-12
    assert sol.x[2] >= -1e-9


@pytest.mark.parametrize("compiled_path", PATHS)
def test_contradictory_hard_rows_close_nothing_and_are_found_infeasible(
    compiled_path: bool,
) -> None:
    """``x_0 >= 1`` and ``x_0 <= -1``, both violated at the start: opposite rows past their
    bounds are not a closed cone (fixing them would keep ``x_0 = 0`` and call it solved)."""
    from wbqp.errors import InfeasibleConstraints

    hard = Level(np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), [1.0, -np.inf], [np.inf, -1.0])
    posture = Level(np.eye(3), np.zeros(3), np.zeros(3), name="posture")
    with pytest.raises(InfeasibleConstraints, match="admit no solution"):
        HierarchySolver(compiled=compiled_path).solve([posture], hard)
