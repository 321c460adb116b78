"""The 3-D grasp force planner with friction cones (FrictionGraspForcePlanner)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog

from wbqp.control import force
from wbqp.control.force import FrictionGraspForcePlanner, _polish
from wbqp.errors import InvalidInput, WbqpError

# three tips pinching a sphere of radius 35 mm centred at the origin (a thumb opposing two
# fingers), the contact points on the surface and the outward normals
_DIRECTIONS = np.array([[1.0, 0.0, 0.1], [-0.8, 0.5, -0.1], [-0.8, -0.5, 0.0]])
NORMALS = _DIRECTIONS / np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)
POINTS = 0.035 * NORMALS
MASS = 0.1


def _equilibrium_residual(planner, points, normals, f, t, others=(), center=(0, 0, 0)):
    """``W_f f + W_t t + w_o + w_g`` of forces on the held tips (numpy, independently)."""
    total_force = planner.mass * planner.gravity.copy()
    total_moment = np.zeros(3)
    u, v = planner.tangent_basis(normals)
    for p, n, fi, ti, ui, vi in zip(points, normals, f, t, u, v):
        force = -fi * n + ti[0] * ui + ti[1] * vi
        total_force += force
        total_moment += np.cross(p - np.asarray(center), force)
    for p, n, fi in others:
        total_force += -fi * n
        total_moment += np.cross(p - np.asarray(center), -fi * n)
    return np.concatenate([total_force, total_moment / planner.moment_scale])


def _least_friction_ratio(planner, points, normals, f):
    """The least ``alpha`` with which forces ``f`` balance (LP over the friction, scipy)."""
    W_f, W_t = planner.wrench_matrix(points, normals, (0, 0, 0))
    k, m = len(f), planner.facets
    A_ub = np.zeros((m * k, 2 * k + 1))
    for i in range(k):
        A_ub[i * m : (i + 1) * m, 2 * i : 2 * i + 2] = planner._directions
        A_ub[i * m : (i + 1) * m, -1] = -planner._inscribed * f[i]
    c = np.zeros(2 * k + 1)
    c[-1] = 1.0
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(m * k),
                  A_eq=np.hstack([W_t, np.zeros((6, 1))]),
                  b_eq=-(W_f @ f + planner.weight_wrench()),
                  bounds=[(None, None)] * (2 * k) + [(0.0, None)])  # fmt: skip
    assert res.status == 0
    return res.x[-1]


def test_nominal_forces_that_balance_with_friction_come_back_unchanged():
    planner = FrictionGraspForcePlanner(1.0, MASS)
    nominal = np.array([4.0, 2.0, 2.0])
    assert _least_friction_ratio(planner, POINTS, NORMALS, nominal) < 0.9  # they balance
    f = planner.plan(POINTS, NORMALS, np.zeros(3), nominal, [True, True, True])
    assert planner.status == "solved"
    assert np.abs(f - nominal).max() < 1e-6
    assert np.abs(planner.residual).max() < 1e-7


def test_the_result_balances_the_object_inside_the_cones():
    """Nominal forces too weak for the weight (ratio above mu): the planner squeezes."""
    planner = FrictionGraspForcePlanner(0.5, MASS, min_force=0.2)
    nominal = np.array([0.4, 0.2, 0.2])
    assert _least_friction_ratio(planner, POINTS, NORMALS, nominal) > 0.5
    f = planner.plan(POINTS, NORMALS, np.zeros(3), nominal, [True, True, True])
    t = planner.tangential
    assert planner.status == "solved" and (f >= 0.2 - 1e-9).all()
    residual = _equilibrium_residual(planner, POINTS, NORMALS, f, t)
    assert np.abs(residual).max() < 1e-6  # equilibrium
    assert np.allclose(residual, planner.residual, atol=1e-9)
    assert (np.linalg.norm(t, axis=1) <= 0.5 * f + 1e-7).all()  # inside the (inscribed) cones
    assert _least_friction_ratio(planner, POINTS, NORMALS, f) <= 0.5 + 1e-6


def test_the_result_is_the_nearest_balancing_forces():
    """Optimality against an independent solve: the same QP (equilibrium as equality, no
    slack) with quadprog through qpsolvers, and KKT-free: any feasible point costs more."""
    qpsolvers = pytest.importorskip("qpsolvers")
    if "quadprog" not in qpsolvers.available_solvers:
        pytest.skip("needs quadprog")
    planner = FrictionGraspForcePlanner(0.5, MASS, min_force=0.2)
    nominal = np.array([0.4, 0.2, 0.2])
    f = planner.plan(POINTS, NORMALS, np.zeros(3), nominal, [True, True, True])
    W_f, W_t = planner.wrench_matrix(POINTS, NORMALS, (0, 0, 0))
    k, m = 3, planner.facets
    P = np.zeros((3 * k, 3 * k))
    P[:k, :k] = 2.0 * np.eye(k)
    P[k:, k:] = 2.0 * planner.friction_weight * np.eye(2 * k)  # the friction's tie-break
    q = np.zeros(3 * k)
    q[:k] = -2.0 * nominal
    G = np.zeros((m * k + k, 3 * k))
    for i in range(k):
        G[i * m : (i + 1) * m, i] = -planner.friction * planner._inscribed
        G[i * m : (i + 1) * m, k + 2 * i : k + 2 * i + 2] = planner._directions
    G[m * k :, :k] = -np.eye(k)  # f >= f_min
    h = np.concatenate([np.zeros(m * k), -0.2 * np.ones(k)])
    x = qpsolvers.solve_qp(P, q, G, h, np.hstack([W_f, W_t]), -planner.weight_wrench(),
                           solver="quadprog")  # fmt: skip
    assert x is not None
    assert np.abs(f - x[:k]).max() < 1e-7
    assert np.abs(planner.tangential.ravel() - x[k:]).max() < 1e-5  # unique: the least friction
    assert planner.polished
    # and a brute-force check: random feasible points (the reference's f plus moves in the
    # feasible set found by the LP) never come nearer the nominal forces
    rng = np.random.default_rng(0)
    best = np.sum((f - nominal) ** 2)
    for _ in range(30):
        trial = f + rng.uniform(-0.3, 0.3, 3)
        if (trial < 0.2).any():
            continue
        if _least_friction_ratio(planner, POINTS, NORMALS, trial) <= 0.5:
            assert np.sum((trial - nominal) ** 2) >= best - 1e-9


def test_other_tips_and_inactive_tips():
    """A sliding tip's measured force enters the balance; inactive tips are ignored."""
    planner = FrictionGraspForcePlanner(0.8, MASS)
    points = np.vstack([POINTS, 0.035 * np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])])
    normals = np.vstack([NORMALS, [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]])
    measured = np.array([0.0, 0.0, 0.0, 1.5, 7.0])
    nominal = np.array([3.0, 1.5, 1.5, 0.7, 0.0])
    holding = [True, True, True, False, False]
    active = [True, True, True, True, False]
    f = planner.plan(points, normals, measured, nominal, holding, active=active)
    assert np.array_equal(f[3:], nominal[3:])  # passed through
    residual = _equilibrium_residual(planner, POINTS, NORMALS, f[:3], planner.tangential,
                                     others=[(points[3], normals[3], 1.5)])  # fmt: skip
    assert np.abs(residual).max() < 1e-6
    assert (np.linalg.norm(planner.tangential, axis=1) <= 0.8 * f[:3] + 1e-7).all()


def test_no_balance_within_the_trust_region_gives_the_least_residual():
    """One tip cannot hold a weight off its normal's line: the L1 residual is the weight's
    part friction cannot take, the force stays within its trust region."""
    planner = FrictionGraspForcePlanner(0.5, MASS, max_change=1.0)
    f = planner.plan(POINTS[:1], NORMALS[:1], [0.0], [1.0], [True])
    assert planner.status == "solved"
    assert 0.1 <= f[0] <= 2.0 + 1e-9
    assert np.abs(planner.residual).max() > 0.1  # a single tip on a sphere has no moment arm


def test_warm_started_solves_follow_changing_nominal_forces():
    planner = FrictionGraspForcePlanner(1.0, MASS)
    cold = FrictionGraspForcePlanner(1.0, MASS)
    for scale in np.linspace(1.0, 2.0, 6):
        nominal = scale * np.array([4.0, 2.0, 2.0])
        f = planner.plan(POINTS, NORMALS, np.zeros(3), nominal, [True] * 3)
        cold._qp = None
        assert np.abs(f - cold.plan(POINTS, NORMALS, np.zeros(3), nominal, [True] * 3)).max() < 1e-6
    assert planner._qp is not None and planner._n == 3  # one QP object, reused


def _captured_polish(monkeypatch):
    """Every call of the planner's polish, with its arguments and its result."""
    calls = []

    def spy(*args):
        result = _polish(*args)
        calls.append((args, result))
        return result

    monkeypatch.setattr(force, "_polish", spy)
    return calls


@pytest.mark.parametrize(("nominal", "friction"), [((4.0, 2.0, 2.0), 1.0), ((0.4, 0.2, 0.2), 0.5)])
def test_the_result_does_not_carry_proxqps_last_bits(monkeypatch, nominal, friction):
    """The polish gives the same bits from any iterate near the optimum (ProxQP's last bits
    depend on its buffers' addresses, so they differ from process to process)."""
    calls = _captured_polish(monkeypatch)
    planner = FrictionGraspForcePlanner(friction, MASS, min_force=0.2)
    f = planner.plan(POINTS, NORMALS, np.zeros(3), np.array(nominal), [True] * 3)
    assert planner.polished and len(calls) == 1
    (*data, x, k), polished = calls[0]
    assert np.array_equal(f, polished[:k])
    rng = np.random.default_rng(1)
    for _ in range(5):
        jittered = x + rng.uniform(-1e-11, 1e-11, x.size)
        again = _polish(*data, jittered, k)
        assert again is not None and again.tobytes() == polished.tobytes()


def test_the_polish_refuses_a_point_that_is_not_near_the_optimum(monkeypatch):
    calls = _captured_polish(monkeypatch)
    planner = FrictionGraspForcePlanner(0.5, MASS, min_force=0.2)
    planner.plan(POINTS, NORMALS, np.zeros(3), np.array([0.4, 0.2, 0.2]), [True] * 3)
    (*data, x, k), polished = calls[0]
    moved = x.copy()
    moved[0] += 1e-3  # the same active set, but the normal forces far from the optimum's
    assert _polish(*data, moved, k) is None
    assert polished is not None


def test_a_qp_proxqp_calls_infeasible_with_the_tie_break_is_solved_without_it():
    """ProxQP 0.8 stops at PRIMAL_INFEASIBLE on this always-feasible QP (narrow cones, weak
    nominal forces) with the tie-break's curvature; the planner solves it again without."""
    planner = FrictionGraspForcePlanner(0.05, MASS)
    f = planner.plan(POINTS, NORMALS, np.zeros(3), np.array([0.01, 0.01, 0.01]), [True] * 3)
    assert planner.status == "retried" and planner.polished
    assert (f > 1.0).all()  # the squeeze narrow cones need, not the nominal 0.01 N
    residual = _equilibrium_residual(planner, POINTS, NORMALS, f, planner.tangential)
    np.testing.assert_allclose(residual, planner.residual, rtol=0, atol=1e-9)
    # nearly balanced (the L1 penalty leaves 4.9e-3 on a moment row, moments over s; the
    # weight is 0.98 N)
    assert np.abs(residual).max() < 0.01
    assert (np.linalg.norm(planner.tangential, axis=1) <= 0.05 * f + 1e-7).all()


def test_no_holding_tip_returns_the_nominal_forces():
    planner = FrictionGraspForcePlanner(1.0, MASS)
    nominal = np.array([1.0, 2.0, 3.0])
    planner.plan(POINTS, NORMALS, np.zeros(3), nominal, [True] * 3)
    assert planner.polished
    f = planner.plan(POINTS, NORMALS, np.zeros(3), nominal, [False] * 3)
    assert np.array_equal(f, nominal) and planner.status == "none" and not planner.polished


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"friction": 0.0}, "friction"),
        ({"friction": math.nan}, "friction"),
        ({"mass": -1.0}, "mass"),
        ({"facets": 2}, "facets"),
        ({"facets": 8.0}, "facets"),
        ({"min_force": -0.1}, "min_force"),
        ({"max_change": 0.0}, "max_change"),
        ({"penalty": 0.0}, "penalty"),
        ({"friction_weight": 0.0}, "friction_weight"),
        ({"gravity": (0.0, -9.81)}, "gravity"),
    ],
)
def test_bad_parameters_are_refused(kwargs, name):
    args = {"friction": 1.0, "mass": MASS, **kwargs}
    with pytest.raises(InvalidInput, match=name) as info:
        FrictionGraspForcePlanner(**args)
    assert isinstance(info.value, WbqpError)


def test_bad_inputs_are_refused():
    planner = FrictionGraspForcePlanner(1.0, MASS)
    nominal, hold = np.ones(3), [True] * 3
    with pytest.raises(InvalidInput, match="measured"):
        planner.plan(POINTS, NORMALS, np.zeros(2), nominal, hold)
    with pytest.raises(InvalidInput, match="shape"):
        planner.plan(POINTS[:2], NORMALS, np.zeros(3), nominal, hold)
    bad = POINTS.copy()
    bad[1, 0] = np.nan
    with pytest.raises(InvalidInput, match="finite"):
        planner.plan(bad, NORMALS, np.zeros(3), nominal, hold)
    with pytest.raises(InvalidInput, match="unit"):
        planner.plan(POINTS, 2.0 * NORMALS, np.zeros(3), nominal, hold)
    with pytest.raises(InvalidInput, match="nominal"):
        planner.plan(POINTS, NORMALS, np.zeros(3), [1.0, math.inf, 1.0], hold)
