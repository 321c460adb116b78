"""Hard rows are held to round-off, not to the round-off allowance of the levels' rows.

The hard rows are pushed at their own bounds (only the levels' fixed inequality rows are
widened by ``fix_tolerance``) and checked to ``HARD_TOLERANCE``; rows that leave the rows in
force (fixed as binding, or constant in the remaining basis) take their residual
components out of ``Z`` (``cascade._exact_null``), so that no later level moves them.
Before, the widening ``1e-9 (1 + |bound|)`` showed as 4e-9 on the planar exchange and 3e-8
on the Alex ik set, and the residual components as 1.6e-9 on the ik set, 4.5e-11 on the
Alex conflict tick.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.bench.sets import TestSet
from wbqp.hierarchy import HierarchySolver, Level, cascade, compiled
from wbqp.hierarchy.cascade import EXACT_FLOOR, EXACT_LIMIT, HARD_TOLERANCE, _exact_null, _Run
from wbqp.hierarchy.random_problems import HierarchyStream

from .test_conflicts import DATA, alex_levels

NUMBA = pytest.mark.skipif(not compiled.AVAILABLE, reason="needs numba")
PATHS = [False, pytest.param(True, marks=NUMBA)]
Problem = tuple[tuple[Level, ...], tuple[Level, ...]]
# Held rows sit at their bound (round-off); checked ones within HARD_TOLERANCE; dropped ones
# move by at most EXACT_FLOOR per unit step of a later level.
RELATIVE_BOUND = 1e-11


def _worst_relative(hard: list[Level] | tuple[Level, ...], x: np.ndarray) -> float:
    """Largest violation of a hard row, relative to ``1 + |bound|``."""
    worst = 0.0
    for block in hard:
        ax = block.A @ x
        below = (block.lower - ax) / (1.0 + np.minimum(np.abs(block.lower), 1e300))
        above = (ax - block.upper) / (1.0 + np.minimum(np.abs(block.upper), 1e300))
        worst = max(worst, float(np.max(below, initial=0.0)), float(np.max(above, initial=0.0)))
    return worst


def _stream_worst(problems: list[Problem], compiled_path: bool) -> tuple[float, float, int]:
    """Solve in stream order: the worst relative and absolute hard violation, QPs solved."""
    solver = HierarchySolver(compiled=compiled_path)
    relative = absolute = 0.0
    qps = 0
    for levels, hard in problems:
        sol = solver.solve(levels, hard)
        relative = max(relative, _worst_relative(hard, sol.x))
        absolute = max(absolute, sol.constraint_violation)
        qps += sol.qp_solves
    return relative, absolute, qps


@pytest.mark.parametrize("compiled_path", PATHS)
def test_hard_rows_hold_on_the_planar_exchange(real_set: TestSet, compiled_path: bool) -> None:
    problems = [(p.levels, p.constraints) for p in real_set.problems]
    relative, absolute, _ = _stream_worst(problems, compiled_path)
    # (measured 3e-16; 1e-9 relative, 4e-9 absolute with the widened hard rows)
    assert relative <= RELATIVE_BOUND and absolute <= 1e-10


@pytest.mark.parametrize("compiled_path", PATHS)
def test_hard_rows_hold_on_the_alex_ik_set(ik_set: TestSet, compiled_path: bool) -> None:
    """Level 2 conflicts with the joint limits: its binding rows are fixed, the posture
    level moves in what is left (the rows' residual components removed)."""
    problems = [(p.levels, p.constraints) for p in ik_set.problems]
    relative, absolute, _ = _stream_worst(problems, compiled_path)
    # (measured 3e-12 relative, 5e-12 absolute; before: 1e-9 and 3e-8 with the widened
    # rows, then 6e-10 absolute from the residual components alone)
    assert relative <= RELATIVE_BOUND and absolute <= 1e-10


@pytest.mark.parametrize("compiled_path", PATHS)
def test_hard_rows_hold_on_random_streams(compiled_path: bool) -> None:
    problems: list[Problem] = []
    for n, seed, ticks in ((22, 0, 40), (22, 2, 20), (40, 3, 10)):  # seed 2: QPs now and then
        stream = HierarchyStream(n, seed=seed)
        problems += [(p.levels, p.constraints) for p in map(stream.problem, range(ticks))]
    relative, absolute, qps = _stream_worst(problems, compiled_path)
    assert qps >= 3  # the rows checked after a QP's refinement too
    assert relative <= RELATIVE_BOUND and absolute <= 1e-10


def _alex() -> tuple[list[Level], list[Level]]:
    import gzip
    import json

    raw = json.loads(gzip.decompress(DATA.read_bytes()))
    data = {
        key: np.array(item["values"], dtype=np.float64).reshape(item["shape"])
        for key, item in raw.items()
    }
    return alex_levels(data)


@pytest.mark.parametrize("compiled_path", PATHS)
def test_rows_fixed_by_a_level_in_conflict_stay_at_their_bound(compiled_path: bool) -> None:
    """The Alex conflict tick: level 2 holds joints at their limits; the posture level must
    not move them (4.5e-11 off before their residual components were removed)."""
    levels, hard = _alex()
    sol = HierarchySolver(compiled=compiled_path).solve(levels, hard)
    box = hard[0]
    at_bound = np.minimum(np.abs(sol.x - box.lower), np.abs(sol.x - box.upper)) < 1e-7
    assert np.count_nonzero(at_bound) >= 3
    assert _worst_relative(hard, sol.x) <= 1e-13  # (measured 2e-15)


def test_hard_rows_are_pushed_at_their_own_bounds() -> None:
    """Hard rows: ``LU`` is the raw bounds, the check bounds ``HARD_TOLERANCE (1 + |b|)`` out;
    a level's fixed rows keep the ``fix_tolerance`` widening."""
    rng = np.random.default_rng(0)
    n, m = 5, 8
    lower = -rng.uniform(0.1, 30.0, m)
    upper = rng.uniform(0.1, 30.0, m)
    lower[0] = -np.inf
    upper[1] = np.inf
    hard = Level(rng.standard_normal((m, n)), lower, upper)
    solver = HierarchySolver(compiled=False)
    run = _Run(solver, [], hard)
    run._push_hard(hard)
    np.testing.assert_array_equal(run.LU[:m].T, [lower, upper])
    scale = 1.0 + np.minimum(np.abs([lower, upper]), 1e300)
    np.testing.assert_allclose(
        run.chk[:, :m], [lower - HARD_TOLERANCE * scale[0], upper + HARD_TOLERANCE * scale[1]]
    )
    level = _Run(solver, [], hard)
    level._push(hard.A, np.array((lower, upper)))
    assert np.all(level.LU[2:m, 0] < lower[2:]) and np.all(level.LU[2:m, 1] > upper[2:])


def _basis(rng: np.random.Generator, n: int, r: int) -> np.ndarray:
    return np.linalg.qr(rng.standard_normal((n, r)))[0]


def test_exact_null_removes_residual_components_and_keeps_the_basis_orthonormal() -> None:
    rng = np.random.default_rng(3)
    n, r = 12, 5
    Z = _basis(rng, n, r)
    D0 = rng.standard_normal((4, n))
    D0 -= (D0 @ Z) @ Z.T  # rows Z cannot move
    residual = 1e-9 * rng.standard_normal((4, r))
    D = D0 + residual @ Z.T  # ... but for components of 1e-9
    D = np.concatenate((D, D[1:2]))  # a repeated row (dependent: kept once)
    np.testing.assert_allclose(D @ Z, np.concatenate((residual, residual[1:2])), atol=1e-15)
    out = _exact_null(Z, D)
    assert np.abs(D @ out).max() <= 1e-15
    assert np.abs(out - Z).max() <= 1e-8  # a correction of the size of the components
    assert np.abs(out.T @ out - np.eye(r)).max() <= 1e-15


def test_exact_null_leaves_round_off_and_nearly_dependent_rows_alone() -> None:
    rng = np.random.default_rng(4)
    n, r = 10, 4
    Z = _basis(rng, n, r)
    D = rng.standard_normal((3, n))
    D -= (D @ Z) @ Z.T
    below = D + 0.1 * EXACT_FLOOR * rng.standard_normal((3, r)) @ Z.T
    assert _exact_null(Z, below) is Z  # below the floor: nothing to remove
    # two rows 1e-6 apart whose components differ by 1e-9: X ~ 1e-3 would be needed
    near = np.stack((D[0], D[0] + 1e-6 * D[1]))
    near = near + np.array([[0.0], [1e-9]]) * Z[:, 0]
    assert 1e-12 < np.abs(near @ Z).max() and _exact_null(Z, near) is Z
    assert EXACT_LIMIT < 1e-3


def test_exact_null_is_used_by_the_cascade(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without it the Alex conflict tick leaves a fixed joint row 4.5e-11 off its bound."""
    levels, hard = _alex()
    monkeypatch.setattr(cascade, "_exact_null", lambda Z, D: Z)
    sol = HierarchySolver(compiled=False).solve(levels, hard)
    assert _worst_relative(hard, sol.x) > 1e-12
