import math

import numpy as np
import pytest

from wbqp.constraints import JointLimits
from wbqp.errors import InvalidInput, WbqpError

from .helpers import assert_relative, central_difference, random_states

DT = 0.002


def test_band_is_symmetric_in_radians(planar_robot):
    limits = JointLimits.band(planar_robot, degrees=110.0)
    lower, upper, velocity = limits.limits(planar_robot)
    np.testing.assert_allclose(upper, np.full(14, math.radians(110.0)))
    np.testing.assert_allclose(lower, -upper)
    np.testing.assert_allclose(velocity, planar_robot.velocity_limits)


def test_default_band_is_the_robot_limits(planar_robot):
    lower, upper, _ = JointLimits().limits(planar_robot)
    np.testing.assert_array_equal(lower, planar_robot.lower_limits)
    np.testing.assert_array_equal(upper, planar_robot.upper_limits)


def test_rows_are_the_joint_columns_only(grasp4, state0):
    """A q~dot = qdot: A is the derivative of q w.r.t. q~ (finite differences)."""
    rows = JointLimits.band(grasp4.robot).compute_rows(grasp4, state0, DT)
    assert rows.A.shape == (14, grasp4.n)
    fd = central_difference(grasp4, state0, lambda s: s.q)
    assert_relative(rows.A, fd)
    assert np.all(rows.A[:, 14:] == 0.0)


def test_rows_inside_the_band_allow_both_directions(grasp4, state0):
    limits = JointLimits.band(grasp4.robot, horizon=0.01)
    rows = limits.compute_rows(grasp4, state0, DT)
    _, upper, _ = limits.limits(grasp4.robot)
    assert np.all(rows.lower < 0.0) and np.all(rows.upper > 0.0)
    expected_upper = np.minimum((upper - state0.q) / 0.01, 3.0)
    np.testing.assert_allclose(rows.upper, expected_upper)


def test_default_horizon_is_dt_over_gain(grasp4, state0):
    limits = JointLimits(lower=-0.2, upper=0.2, velocity_limits=1e3, gain=0.5)
    rows = limits.compute_rows(grasp4, state0, DT)
    np.testing.assert_allclose(rows.upper, 0.5 * (0.2 - state0.q) / DT)
    np.testing.assert_allclose(rows.lower, 0.5 * (-0.2 - state0.q) / DT)


@pytest.mark.parametrize("offset", [0.0, 1e-4, 0.05, 2.0])
def test_rows_at_and_beyond_the_upper_limit_never_ask_to_worsen(grasp4, state0, offset):
    limits = JointLimits(lower=-1.0, upper=1.0, horizon=0.01, velocity_limits=3.0)
    q = state0.q.copy()
    q[4] = 1.0 + offset
    q[9] = -1.0 - offset
    rows = limits.compute_rows(grasp4, state0.replace(q=q), DT)
    assert np.all(rows.lower <= rows.upper)
    assert rows.upper[4] <= 0.0 and rows.lower[9] >= 0.0
    if offset > 0.0:
        assert rows.upper[4] < 0.0  # comes back
        assert rows.lower[9] > 0.0
    if offset == 2.0:  # far out: the damper asks more than the velocity limit allows
        assert rows.upper[4] == rows.lower[4] == -3.0
        assert rows.upper[9] == rows.lower[9] == 3.0


def test_cost_zero_inside_positive_outside_and_continuous(grasp4, state0):
    limits = JointLimits(lower=-1.0, upper=1.0, k=5.0, delta=2.0)
    q = np.clip(state0.q, -0.9, 0.9)
    assert limits.cost(grasp4, state0.replace(q=q)) == 0.0
    assert np.all(limits.cost_gradient(grasp4, state0.replace(q=q)) == 0.0)
    values = []
    for excess in (0.0, 1e-9, 1e-6, 1e-3, 0.1):
        q_out = q.copy()
        q_out[2] = 1.0 + excess
        values.append(limits.cost(grasp4, state0.replace(q=q_out)))
    assert values[0] == 0.0
    assert all(v > 0.0 for v in values[2:])
    assert values[2] < 1e-10  # continuous: k (exp(delta e^2) - 1) ~ k delta e^2
    np.testing.assert_allclose(values[4], 5.0 * (math.exp(2.0 * 0.1**2) - 1.0))
    printed = 5.0 * math.exp(2.0 * 1e-9**2) - 1.0  # the paper's k e^(..) - 1 jumps to k - 1
    assert printed > 3.9


def test_cost_gradient_matches_finite_differences(grasp4, state0):
    limits = JointLimits(lower=-0.5, upper=0.6, k=5.0, delta=2.0)
    for state in random_states(grasp4, state0, count=3, seed=1):
        assert limits.cost(grasp4, state) > 0.0
        fd = central_difference(grasp4, state, lambda s: limits.cost(grasp4, s))
        assert_relative(limits.cost_gradient(grasp4, state), fd)


def test_bad_input_raises_naming_the_value(planar_robot):
    with pytest.raises(InvalidInput, match=r"lower > upper at joint 0.*lower = 1\.0"):
        JointLimits(lower=1.0, upper=-1.0)
    with pytest.raises(InvalidInput, match="joint 3"):
        JointLimits(lower=np.zeros(14), upper=np.r_[np.ones(3), -1.0, np.ones(10)])
    with pytest.raises(InvalidInput, match="horizon"):
        JointLimits(horizon=-0.01)
    with pytest.raises(InvalidInput, match="velocity_limits"):
        JointLimits(velocity_limits=0.0)
    with pytest.raises(InvalidInput, match="gain"):
        JointLimits(gain=1.5)
    with pytest.raises(InvalidInput, match="degrees"):
        JointLimits.band(planar_robot, degrees=-5.0)
    with pytest.raises(WbqpError, match="length 14"):
        JointLimits(lower=np.zeros(3)).limits(planar_robot)


def test_bad_dt_raises(grasp4, state0):
    with pytest.raises(InvalidInput, match="dt"):
        JointLimits().compute_rows(grasp4, state0, 0.0)
