"""The grasp force planner (issue 6): zero net planar wrench from the holding tips' forces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbqp.control.force import GraspForcePlanner
from wbqp.errors import InvalidInput

# The case study at force closure (a kinematic run's contact points and normals): tips 1, 2
# hold antipodally on the flats at x = -0.035 m, tips 3, 4 at the flat/arc junctions.
POINTS = np.array([[-0.035, 0.04, 0.0], [-0.035, -0.04, 0.0], [0.05, 0.04, 0.0], [0.05, -0.04, 0]])
NORMALS = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
HOLDING = np.array([True, True, False, False])


def wrench(points, normals, forces, position=(0.0, 0.0, 0.0), yaw=0.0, scale=0.05):
    """Net planar wrench on the object, written out independently (world frame, rotated)."""
    F, M = np.zeros(2), 0.0
    o = np.asarray(position)
    for p, n, f in zip(points, normals, forces):
        force = -f * n[:2]
        r = p[:2] - o[:2]
        F += force
        M += r[0] * force[1] - r[1] * force[0]
    c, s = np.cos(yaw), np.sin(yaw)
    F = np.array([c * F[0] + s * F[1], -s * F[0] + c * F[1]])  # into the object frame
    return np.array([F[0], F[1], M / scale])


def test_wrench_matrix_matches_an_independent_sum():
    rng = np.random.default_rng(1)
    planner = GraspForcePlanner()
    forces = rng.uniform(0.1, 3.0, 4)
    for yaw, position in ((0.0, (0, 0, 0)), (0.3, (0.01, -0.02, 0.0))):
        assert np.allclose(
            planner.net_wrench(POINTS, NORMALS, forces, position, yaw),
            wrench(POINTS, NORMALS, forces, position, yaw),
            atol=1e-14,
        )


def test_case_study_balanced_others_give_zero_wrench_and_the_mean_squeeze():
    planner = GraspForcePlanner(min_force=0.1)
    measured = np.array([0.0, 0.0, 0.3, 0.3])  # holding tips' readings are not used
    nominal = np.array([2.0, 1.5, 0.05, 0.05])
    f = planner.plan(POINTS, NORMALS, measured, nominal, HOLDING)
    assert np.array_equal(f[2:], nominal[2:])  # the other tips' demands pass through
    total = np.concatenate([f[:2], measured[2:]])
    assert np.abs(wrench(POINTS, NORMALS, total)).max() < 1e-6
    assert f[:2] == pytest.approx([1.75, 1.75], abs=1e-5)  # nearest the nominal squeeze


def test_case_study_imbalance_of_the_other_tips_is_cancelled():
    # tip 3 (upper junction) pushes 0.4 N, tip 4 (lower junction) 0.1 N, and the holding
    # tips sit at different x (one slid): their force difference balances fy and mz
    points = POINTS.copy()
    points[1, 0] = 0.0
    planner = GraspForcePlanner(min_force=0.1, max_change=5.0)  # the balance is 2.1 N away
    measured = np.array([0.0, 0.0, 0.4, 0.1])
    f = planner.plan(points, NORMALS, measured, [2.0, 2.0, 0.4, 0.1], HOLDING)
    total = np.concatenate([f[:2], measured[2:]])
    assert np.abs(wrench(points, NORMALS, total)).max() < 1e-6
    assert (f[:2] >= 0.1 - 1e-9).all()
    assert abs(f[0] - f[1]) > 0.1  # not the nominal forces: they would leave a wrench
    assert np.abs(wrench(points, NORMALS, [2.0, 2.0, 0.4, 0.1])).max() > 0.1


def test_minimum_force_binds():
    planner = GraspForcePlanner(min_force=0.5)
    f = planner.plan(POINTS, NORMALS, [0, 0, 0.2, 0.2], [0.05, 0.05, 0.2, 0.2], HOLDING)
    assert f[:2] == pytest.approx([0.5, 0.5], abs=1e-6)
    assert np.abs(wrench(POINTS, NORMALS, [*f[:2], 0.2, 0.2])).max() < 1e-6


def test_infeasible_case_study_gives_the_bounded_least_squares_wrench():
    # tips 3, 4 on the arcs push towards -x: tips with normals along y cannot balance it
    points, normals = POINTS.copy(), NORMALS.copy()
    points[2:, :2] = [[0.0618, 0.0361], [0.0657, -0.0324]]
    normals[2:, :2] = [[0.591, 0.806], [0.786, -0.618]]
    measured = np.array([0.0, 0.0, 0.05, 0.05])
    planner = GraspForcePlanner(min_force=0.1)
    f = planner.plan(points, normals, measured, [2.0, 2.0, 0.05, 0.05], HOLDING)
    residual = wrench(points, normals, [*f[:2], *measured[2:]])
    assert residual[0] == pytest.approx(-0.05 * (0.591 + 0.786), abs=1e-9)  # what is left
    # fy and mz balanced as well as the bounds allow: compare with a dense grid search
    grid = np.linspace(0.1, 4.0, 391)
    best = min(
        np.sum(wrench(points, normals, [a, b, 0.05, 0.05])[1:] ** 2) for a in grid for b in grid
    )
    assert np.sum(residual[1:] ** 2) <= best + 1e-9


def test_random_feasible_grasps_reach_zero_wrench_and_warm_start():
    rng = np.random.default_rng(7)
    planner = GraspForcePlanner(min_force=0.1, max_change=5.0)  # f_true is up to 1 N away
    for trial in range(20):
        angles = rng.uniform(0, 2 * np.pi, 4)
        normals = np.zeros((5, 3))
        normals[:4, :2] = np.column_stack([np.cos(angles), np.sin(angles)])
        points = 0.05 * normals + np.c_[rng.normal(0, 0.01, (5, 2)), np.zeros(5)]
        f_true = rng.uniform(0.5, 2.0, 4)
        # a fifth tip whose force cancels the holding tips' wrench at f_true exactly
        W = planner.wrench_matrix(points[:4], normals[:4])
        fx, fy, m = W @ f_true  # on the object; the fifth tip must give -(fx, fy, m)
        f5 = float(np.hypot(fx, fy))
        n5 = np.array([fx, fy]) / f5  # force on the object -f5 n5 = -(fx, fy)
        normals[4, :2] = n5
        points[4, :2] = (m * planner.moment_scale / f5) * np.array([n5[1], -n5[0]])
        assert np.allclose(planner.net_wrench(points, normals, [*f_true, f5]), 0, atol=1e-12)
        measured = np.array([0.0, 0.0, 0.0, 0.0, f5])
        nominal = np.array([1.0, 1.0, 1.0, 1.0, f5])
        holding = np.array([True, True, True, True, False])
        f = planner.plan(points, normals, measured, nominal, holding)
        assert np.abs(planner.net_wrench(points, normals, [*f[:4], f5])).max() < 1e-7, trial
        assert (f[:4] >= 0.1 - 1e-9).all()
        # the same problem again: the warm start has (nearly) nothing to do
        planner.plan(points, normals, measured, nominal, holding)
        assert planner.iterations <= 4, trial


def test_the_trust_region_bounds_an_unbalanceable_demand():
    """The exchange's start on PyBullet: tip 4 touching with 5.8 N on an arc, which holding
    tips 1, 2 (normals along y, nearly antipodal) can balance in fy and mz only by a huge
    squeeze; unbounded the planner asked 72 N, with the trust region it stays near 2 N."""
    points = np.array(
        [[-0.035, 0.04, 0], [-0.0351, -0.04, 0], [0.064, 0.0342, 0], [0.0673, -0.03, 0]]
    )
    normals = np.array([[0, 1.0, 0], [0, -1.0, 0], [0.7021, 0.712, 0], [0.8674, -0.4977, 0]])
    measured = np.array([2.0, 2.0, 0.0, 5.83])
    nominal = np.array([2.0, 2.0, 0.0, 0.05])
    active = np.array([True, True, False, True])
    for delta in (0.5, 1.0):
        planner = GraspForcePlanner(max_change=delta)
        f = planner.plan(points, normals, measured, nominal, HOLDING, active=active)
        assert np.all(np.abs(f[:2] - 2.0) <= delta + 1e-12)
        assert np.abs(f[:2] - 2.0).max() > delta - 1e-6  # it does use the region
    unbounded = GraspForcePlanner(max_change=math.inf)
    wide = unbounded.plan(points, normals, measured, nominal, HOLDING, active=active)
    assert wide[:2].max() > 50.0  # what the trust region prevents


def test_no_holding_tip_and_bad_inputs():
    planner = GraspForcePlanner()
    nominal = np.array([1.0, 1.0, 0.1, 0.1])
    assert np.array_equal(
        planner.plan(POINTS, NORMALS, np.zeros(4), nominal, np.zeros(4, bool)), nominal
    )
    # a holding tip that does not touch keeps its nominal force
    f = planner.plan(POINTS, NORMALS, np.zeros(4), nominal, HOLDING, active=[True, False, 1, 1])
    assert f[1] == 1.0
    bad = POINTS.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InvalidInput):
        planner.plan(bad, NORMALS, np.zeros(4), nominal, HOLDING)
    with pytest.raises(InvalidInput):
        GraspForcePlanner(min_force=-1.0)
    for bad_change in (0.0, -1.0, math.nan, True, "1"):
        with pytest.raises(InvalidInput, match="max_change"):
            GraspForcePlanner(max_change=bad_change)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput):
        planner.plan(POINTS, NORMALS, np.zeros(3), nominal, HOLDING)
