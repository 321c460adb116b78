import numpy as np
import pytest

from wbqp.constraints import ContactSpeed
from wbqp.errors import InvalidInput
from wbqp.model.rotations import log3


def test_rows_bound_sliding_speed_and_frame_turn_rate(grasp4, state0):
    """Speed rows on the free u columns; turn rows = the Gauss frame's yaw rate (planar)."""
    constraint = ContactSpeed(max_speed=0.05, max_turn_rate=0.75)
    rows = constraint.compute_rows(grasp4, state0, 0.002)
    nv = grasp4.robot.nv
    u_columns = [nv + j for j, (_, k) in enumerate(grasp4.eta_layout) if k == 0]
    assert len(u_columns) == 2  # tips 3, 4 slide
    speed = rows.A[:2]
    np.testing.assert_array_equal(speed[:, u_columns], np.eye(2))
    np.testing.assert_allclose(rows.upper[:2], 0.05)
    # both sliding tips start on corner arcs (curvature 50 1/m): one yaw row each
    turn = rows.A[2:]
    assert turn.shape == (2, grasp4.n)
    h = 1e-6
    for row, i in zip(turn, (2, 3)):
        surface = grasp4.contacts[i].surface
        xi = state0.eta[i, :2]
        R1 = surface.evaluate(xi + np.array([h, 0.0])).gauss_frame
        R2 = surface.evaluate(xi - np.array([h, 0.0])).gauss_frame
        yaw_rate = log3(R1 @ R2.T)[2] / (2 * h)
        column = u_columns[i - 2]
        assert row[column] == pytest.approx(yaw_rate, rel=1e-6)
        assert abs(yaw_rate) == pytest.approx(50.0, rel=1e-9)
    np.testing.assert_allclose(rows.upper[2:], 0.75)
    np.testing.assert_allclose(rows.lower, -rows.upper)


def test_without_turn_rate_and_costs(grasp4, state0):
    constraint = ContactSpeed(max_speed=0.1, max_turn_rate=None)
    assert constraint.compute_rows(grasp4, state0, 0.002).A.shape == (2, grasp4.n)
    assert constraint.cost(grasp4, state0) == 0.0
    assert not np.any(constraint.cost_gradient(grasp4, state0))
    with pytest.raises(InvalidInput, match="max_speed"):
        ContactSpeed(max_speed=0.0)
