"""Conflicting levels: binding rows fixed for the lower levels, scaled QPs, exact optima.

The fixture ``data/alex_conflict.json.gz`` (arrays as ``{"shape", "values"}``, exact float
reprs) holds one tick of the Alex fingertip IK probe
(``benchmarks/ik_alex_probe.py``: 39 joints; level 1 four index/thumb tips, level 2 six
other tips, level 3 the posture; the joint-limit box), on which the cascade used to fail
(ProxSuite at MAX_ITER warm and cold on the posture level, then DAQP "not found": the
posture's feasible set had no interior), and one level-2 QP of the same probe whose small
curvatures (largest diagonal of ``H`` ~ 8e-3) made ProxSuite crawl.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest
import qpsolvers
import scipy.sparse
from scipy.optimize import lsq_linear

from wbqp.bench.reference import DaqpNativeHierarchy
from wbqp.hierarchy import HierarchySolver, Level
from wbqp.hierarchy.backends import ProxQPBackend
from wbqp.hierarchy.cascade import _scale_objective

from .test_cascade import assert_lexicographic

DATA = Path(__file__).parent / "data" / "alex_conflict.json.gz"


@pytest.fixture(scope="module")
def alex() -> dict[str, np.ndarray]:
    raw = json.loads(gzip.decompress(DATA.read_bytes()))
    return {
        key: np.array(item["values"], dtype=np.float64).reshape(item["shape"])
        for key, item in raw.items()
    }


def alex_levels(data: dict[str, np.ndarray]) -> tuple[list[Level], list[Level]]:
    levels = [
        Level(data[f"level{i}_A"], data[f"level{i}_lower"], data[f"level{i}_upper"], name=str(i))
        for i in range(3)
    ]
    hard = [Level(data["hard_A"], data["hard_lower"], data["hard_upper"], name="limits")]
    return levels, hard


def test_alex_tick_that_held_is_solved_in_closed_form_at_the_lexicographic_optimum(alex):
    levels, hard = alex_levels(alex)
    sol = HierarchySolver("proxqp").solve(levels, hard)
    assert sol.status == "solved" and not sol.events
    assert sol.qp_solves == 0 and sol.closed_form_solves >= 3
    box = hard[0]
    assert sol.constraint_violation <= 1e-8
    # Level 1 alone under the box: an exact bounded least squares (active-set BVLS).
    A1, b1 = levels[0].A, levels[0].lower
    fit = lsq_linear(A1, b1, bounds=(box.lower, box.upper), method="bvls", tol=1e-14)
    best1 = np.linalg.norm(A1 @ np.clip(fit.x, box.lower, box.upper) - b1)
    assert sol.violations[0] <= best1 + 1e-9
    # Level 2 conflicts with the limits (joints at their velocity bounds).
    assert sol.violations[1] > 1e-2
    at_bound = np.minimum(np.abs(sol.x - box.lower), np.abs(sol.x - box.upper)) < 1e-7
    assert np.count_nonzero(at_bound) >= 3
    # All three against DAQP's hierarchy with residual variables (an interior-point QP of a
    # level with the ones above held is itself a set without interior). Level 2 is nearly
    # singular: DAQP's tolerance leaves it 4e-6 above ours, which buys its posture ~2.
    reference = DaqpNativeHierarchy().solve(levels, hard)
    assert_not_worse_lexicographically(sol.violations, reference.violations)


def assert_not_worse_lexicographically(ours, reference, rtol=1e-6):
    """At the first level where they differ beyond ``rtol (1 + value)``, ours is smaller."""
    for level, (a, b) in enumerate(zip(ours, reference)):
        tol = rtol * (1.0 + abs(b))
        if a < b - tol:
            return
        assert a <= b + tol, f"level {level}: {a} > reference {b} ({ours} vs {reference})"


def test_alex_tick_gives_the_same_bits_every_time(alex):
    levels, hard = alex_levels(alex)
    first = HierarchySolver("proxqp").solve(levels, hard).x
    for _ in range(3):
        assert HierarchySolver("proxqp").solve(levels, hard).x.tobytes() == first.tobytes()


def test_binding_box_rows_of_a_conflict_leave_the_lower_levels_a_proper_set():
    """A task that conflicts with the box (binding rows with positive multipliers), then a
    posture: exact optimum, no QP, no event (the posture's rows are not a thin slab)."""
    for seed in (8, 18):  # seeds whose task conflicts with the box
        rng = np.random.default_rng(seed)
        n = 9
        A1 = 0.05 * rng.standard_normal((4, n))  # small curvature, as fingertip rows
        levels = [
            Level.equality(A1, 0.1 * rng.standard_normal(4), name="task"),
            Level.equality(rng.standard_normal((3, n)), rng.standard_normal(3), name="second"),
            Level.equality(np.eye(n), rng.uniform(-0.5, 0.5, n), name="posture"),
        ]
        hard = [Level.box(n, -1.0, 1.0)]
        # DAQP's hierarchy with residual variables: exact to its tolerance (the slack-QP
        # reference relaxes each fixed level by 1e-8, which buys its lower levels ~1e-6 here).
        reference = DaqpNativeHierarchy().solve(levels, hard)
        sol = HierarchySolver("proxqp").solve(levels, hard)
        assert reference.violations[0] > 1e-3  # the task cannot be met inside the box
        assert_lexicographic(sol, reference.violations, rtol=1e-6)
        assert sol.qp_solves == 0 and not sol.events
        assert int(np.count_nonzero(np.abs(np.abs(sol.x) - 1.0) < 1e-8)) >= 2  # rows bind


def test_a_tolerance_level_conflict_fixes_nothing():
    """Rows held only at the round-off allowance do not restrict the lower levels."""
    levels = [
        Level.inequality(np.array([[1.0, 1.0]]), lower=[2.0], name="corner"),  # x0 + x1 >= 2
        Level.equality(np.array([[1.0, -1.0]]), [0.5], name="next"),
    ]
    hard = [Level.box(2, -1.0, 1.0)]  # the corner (1, 1) is the only point of level 1
    sol = HierarchySolver("proxqp").solve(levels, hard)
    assert sol.violations[0] <= 1e-8
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=1e-8)


def test_objective_scaling_keeps_the_minimiser_and_unit_curvature(alex):
    H, g = alex["qp_H"].copy(), alex["qp_g"].copy()
    r = H.shape[0]
    assert H.diagonal().max() < 1e-2  # the small curvature of fingertip rows
    H_scaled, g_scaled = H.copy(), g.copy()
    _scale_objective(H_scaled, g_scaled, r)
    assert H_scaled.diagonal().max() == pytest.approx(1.0)
    factor = H.diagonal().max()
    np.testing.assert_allclose(H_scaled * factor, H, rtol=1e-14, atol=1e-18)
    np.testing.assert_allclose(g_scaled * factor, g, rtol=1e-14, atol=1e-18)
    # Slack blocks (unit curvature already) are left alone.
    H_slack = np.eye(r + 2)
    H_slack[:r, :r] = H
    g_slack = np.zeros(r + 2)
    _scale_objective(H_slack, g_slack, r)
    np.testing.assert_array_equal(H_slack[:r, :r], H)


def test_scaled_level_qp_converges_where_the_raw_one_hits_max_iter(alex):
    """ProxSuite (max_iter 500) on a level-2 QP of the probe: the raw objective hits its
    iteration limit; scaled to unit curvature it converges to the same minimiser."""
    H, g, C, lo, up = (alex[k] for k in ("qp_H", "qp_g", "qp_C", "qp_l", "qp_u"))
    raw = ProxQPBackend().solve(0, H, g, C, lo, up, cold=True, feasible=True)
    assert not raw.ok and raw.status == "PROXQP_MAX_ITER_REACHED"
    H_scaled, g_scaled = H.copy(), g.copy()
    _scale_objective(H_scaled, g_scaled, H.shape[0])
    scaled = ProxQPBackend().solve(0, H_scaled, g_scaled, C, lo, up, cold=True, feasible=True)
    assert scaled.ok and scaled.z is not None
    reference = clarabel_qp(H, g, C, lo, up)
    cost = 0.5 * scaled.z @ H @ scaled.z + g @ scaled.z
    best = 0.5 * reference @ H @ reference + g @ reference
    assert cost <= best + 1e-9 * (1.0 + abs(best))


def clarabel_qp(H, g, C, lo, up):
    up_rows, lo_rows = np.isfinite(up), np.isfinite(lo)
    G = np.vstack([C[up_rows], -C[lo_rows]])
    h = np.concatenate([up[up_rows], -lo[lo_rows]])
    x = qpsolvers.solve_qp(
        scipy.sparse.csc_matrix(H + 1e-13 * np.eye(H.shape[0])),
        g,
        scipy.sparse.csc_matrix(G),
        h,
        solver="clarabel",
        tol_gap_abs=1e-12,
        tol_gap_rel=1e-12,
        tol_feas=1e-12,
    )
    assert x is not None
    return x
