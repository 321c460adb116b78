import itertools
import math

import numpy as np
import pytest

from wbqp.constraints import FingerDistance
from wbqp.constraints._common import inverse_distance_cost
from wbqp.errors import InvalidInput, UnknownFrame

from .helpers import assert_relative, central_difference, random_states

DT = 0.002


def test_default_pairs_are_every_fingertip_pair(grasp4, state0):
    labels = [p.label for p in FingerDistance().distances(grasp4, state0)]
    expected = [f"{a}/{b}" for a, b in itertools.combinations(grasp4.robot.fingertips, 2)]
    assert labels == expected


def test_distances_are_pad_centre_distances(grasp4, state0):
    robot = grasp4.robot
    robot.update(state0.q)
    pair = FingerDistance(pairs=[("tip_3", "tip_4")]).distances(grasp4, state0)[0]
    gap = robot.frame_position("tip_3") - robot.frame_position("tip_4")
    assert pair.distance == pytest.approx(np.linalg.norm(gap), abs=1e-15)
    assert pair.distance == pytest.approx(0.0703, abs=5e-4)  # CASE_STUDY: 0.070 m at start


def scalar_pair(pa, pb):
    """One pair's ``d`` and ``n`` in scalar floats: the formula of the class docstring."""
    x, y, z = (float(pa[k]) - float(pb[k]) for k in range(3))
    d = math.sqrt(x * x + y * y + z * z)
    return d, ((x / d, y / d, z / d) if d > 1e-12 else (1.0, 0.0, 0.0))


def test_pair_distances_and_normals_are_the_scalar_formula_bit_for_bit(grasp4, state0):
    """Each pair has the floats of the scalar formula of the class docstring."""
    robot = grasp4.robot
    constraint = FingerDistance()
    for state in random_states(grasp4, state0, count=4, seed=7):
        robot.update(state.q)
        tips = {t: robot.frame_position(t) for t in robot.fingertips}
        for pair in constraint.distances(grasp4, state):
            a, b = pair.label.split("/")
            d, n = scalar_pair(tips[a], tips[b])
            assert pair.distance == d and type(pair.distance) is float
            assert pair.normal.tolist() == list(n)


def test_coincident_tips_get_the_fixed_normal(grasp4, state0, monkeypatch):
    """``d <= 1e-12``: ``n = (1, 0, 0)``, the other pairs unchanged."""
    robot = grasp4.robot
    robot.update(state0.q)
    real = robot._frame
    tip_1, tip_2 = robot.frame_id("tip_1"), robot.frame_id("tip_2")

    def tip_2_on_tip_1(frame_id):
        return real(tip_1 if frame_id == tip_2 else frame_id)

    monkeypatch.setattr(robot, "_frame", tip_2_on_tip_1)
    pairs = FingerDistance().distances(grasp4, state0.replace())
    assert pairs[0].label == "tip_1/tip_2"
    assert pairs[0].distance == 0.0 and pairs[0].normal.tolist() == [1.0, 0.0, 0.0]
    for pair in pairs[1:]:
        a, b = (robot.frame_id(t) for t in pair.label.split("/"))
        d, n = scalar_pair(tip_2_on_tip_1(a)[1], tip_2_on_tip_1(b)[1])
        assert pair.distance == d and pair.normal.tolist() == list(n)


def test_gradient_is_the_derivative_of_the_distance(grasp4, state0):
    """dd/dq~ == n^T (J_a - J_b) (eta columns zero), by central differences."""
    constraint = FingerDistance()
    for state in random_states(grasp4, state0, count=3, seed=2):
        fd = central_difference(
            grasp4, state, lambda s: [p.distance for p in constraint.distances(grasp4, s)]
        )
        analytic = np.array([p.gradient for p in constraint.distances(grasp4, state)])
        assert_relative(analytic, fd)
        assert np.all(analytic[:, 14:] == 0.0)


def test_link_capsule_gradients_match_finite_differences(grasp4, state0):
    constraint = FingerDistance(use_link_capsules=True)
    for state in random_states(grasp4, state0, count=2, seed=3):
        pairs = constraint.distances(grasp4, state)
        links = [p for p in pairs if "link" in p.label]
        assert len(links) == 22  # 8 finger links, pairs on different fingers, no shared hinge
        assert all(p.distance > 0.0 for p in links)
        fd = central_difference(
            grasp4, state, lambda s: [p.distance for p in constraint.distances(grasp4, s)]
        )
        assert_relative(np.array([p.gradient for p in pairs]), fd)


def test_capsule_distance_is_the_segment_distance(grasp4, state0):
    """One capsule pair checked against the closest points of the two axis segments."""
    robot = grasp4.robot
    robot.update(state0.q)
    constraint = FingerDistance(use_link_capsules=True)
    pair = next(
        p
        for p in constraint.distances(grasp4, state0)
        if p.label == "B_finger2_link_2_0/B_finger1_link_2_0"
    )

    def segment(link, length):
        R, p = robot.frame_pose(link)
        return p, p + R[:, 0] * length

    a0, a1 = segment("B_finger1_link_2", 0.074)
    b0, b1 = segment("B_finger2_link_2", 0.074)
    s = np.linspace(0.0, 1.0, 2001)
    pa = a0 + s[:, None] * (a1 - a0)
    pb = b0 + s[:, None] * (b1 - b0)
    brute = np.min(np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=2))
    assert pair.distance == pytest.approx(brute - 2 * 0.004, abs=1e-5)


def test_rows_only_for_close_pairs_with_the_damper_bound(grasp4, state0):
    constraint = FingerDistance(safety_distance=0.08, influence_margin=0.02, gain=0.5)
    pairs = constraint.distances(grasp4, state0)
    rows = constraint.compute_rows(grasp4, state0, DT)
    close = [p for p in pairs if p.distance < 0.1]
    assert rows.A.shape == (len(close), grasp4.n) and len(close) > 0
    for row, p in enumerate(close):
        np.testing.assert_array_equal(rows.A[row], p.gradient)
        assert rows.lower[row] == pytest.approx(-0.5 * (p.distance - 0.08) / DT)
        assert rows.upper[row] == np.inf
        if p.distance < 0.08:  # inside the safety distance: pushed apart
            assert rows.lower[row] > 0.0
        else:
            assert rows.lower[row] <= 0.0
    assert any(p.label == "tip_3/tip_4" and p.distance < 0.08 for p in close)  # tight case


def test_rows_empty_when_far(grasp4, state0):
    rows = FingerDistance(safety_distance=0.01, influence_margin=0.0).compute_rows(
        grasp4, state0, DT
    )
    assert rows.A.shape == (0, grasp4.n) and rows.lower.shape == (0,)


def test_rows_are_feasible_inside_the_safety_distance(grasp4, state0):
    """qdot = t A^T satisfies each single row for large enough t (A != 0)."""
    rows = FingerDistance(safety_distance=0.12).compute_rows(grasp4, state0, DT)
    for a, lower in zip(rows.A, rows.lower):
        assert np.linalg.norm(a) > 1e-3
        x = a * (lower / (a @ a) + 1.0)
        assert a @ x >= lower


def test_cost_eqs_28_29_zero_outside_continuous_at_safety():
    d_s, k = 0.05, 1.0
    d = np.array([0.2, 0.05 + 1e-12, 0.05, 0.05 - 1e-9, 0.04, 0.01])
    value, slope = inverse_distance_cost(d, d_s, k, 1e-3)
    assert value[0] == 0.0 and value[1] == 0.0 and slope[0] == 0.0
    assert value[2] == 0.0 and 0.0 < value[3] < 1e-6  # continuous at d_s
    np.testing.assert_allclose(value[4:], k * (d_s - d[4:]) / d[4:] ** 2)
    np.testing.assert_allclose(slope[4:], k * (d[4:] - 2 * d_s) / d[4:] ** 3)


def test_cost_below_the_floor_is_the_tangent_extension():
    floor = 1e-3
    at, slope_at = inverse_distance_cost(np.array(floor), 0.05, 1.0, floor)
    below, slope_below = inverse_distance_cost(np.array(-0.002), 0.05, 1.0, floor)
    assert np.isfinite(below) and below > at
    assert slope_below == slope_at
    assert below == pytest.approx(at + slope_at * (-0.002 - floor))


def test_cost_and_gradient_match_finite_differences(grasp4, state0):
    constraint = FingerDistance(
        safety_distance=0.12, k=1.0, use_link_capsules=True, link_safety_distance=0.09
    )
    for state in random_states(grasp4, state0, count=2, seed=4):
        assert constraint.cost(grasp4, state) > 0.0
        fd = central_difference(grasp4, state, lambda s: constraint.cost(grasp4, s))
        assert_relative(constraint.cost_gradient(grasp4, state), fd)


def test_cost_zero_when_every_pair_is_outside(grasp4, state0):
    constraint = FingerDistance(safety_distance=0.05)
    assert constraint.cost(grasp4, state0) == 0.0
    assert np.all(constraint.cost_gradient(grasp4, state0) == 0.0)


def test_bad_input(grasp4, state0):
    with pytest.raises(InvalidInput, match=r"safety_distance must be > 0, got -0\.05"):
        FingerDistance(safety_distance=-0.05)
    with pytest.raises(InvalidInput, match="tip_1"):
        FingerDistance(pairs=[("tip_1", "tip_1")])
    with pytest.raises(InvalidInput, match="gain"):
        FingerDistance(gain=0.0)
    with pytest.raises(InvalidInput, match="influence_margin"):
        FingerDistance(influence_margin=-1.0)
    with pytest.raises(UnknownFrame, match=r"'tip_5' \(known: tip_1, tip_2, tip_3, tip_4\)"):
        FingerDistance(pairs=[("tip_1", "tip_5")]).compute_rows(grasp4, state0, DT)
