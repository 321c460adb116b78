import re

import numpy as np
import pytest

from wbqp.errors import InvalidLevel, WbqpError
from wbqp.hierarchy import Level


def test_equality_inequality_and_box_constructors():
    eq = Level.equality([[1.0, 2.0]], [3.0], name="eq")
    assert eq.is_equality.tolist() == [True]
    assert eq.n == 2 and eq.m == 1 and eq.name == "eq"
    ineq = Level.inequality([[1.0, 0.0], [0.0, 1.0]], lower=[0.0, -1.0])
    assert np.all(np.isposinf(ineq.upper))
    assert ineq.is_equality.tolist() == [False, False]
    box = Level.box(3, -1.0, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(box.A, np.eye(3))
    np.testing.assert_array_equal(box.upper, [1.0, 2.0, 3.0])


def test_violation_is_the_distance_to_the_bounds():
    level = Level([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], [0.0, -np.inf, 2.0], [1.0, 0.5, 2.0])
    x = np.array([3.0, 2.0])
    np.testing.assert_allclose(level.violation(x), [2.0, 1.5, 3.0])
    assert level.violation_norm(x) == pytest.approx(np.sqrt(4 + 2.25 + 9))
    assert level.violation_norm(np.array([0.5, 1.5])) == pytest.approx(1.0)  # row 1 only


def test_empty_level():
    level = Level(np.zeros((0, 4)), np.zeros(0), np.zeros(0))
    assert level.m == 0 and level.n == 4
    assert level.violation_norm(np.ones(4)) == 0.0


@pytest.mark.parametrize(
    ("A", "lower", "upper", "message"),
    [
        ([[1.0, np.nan]], [0.0], [1.0], "row 0"),
        ([[1.0, 0.0], [0.0, 1.0]], [0.0, 2.0], [1.0, 1.0], "row 1: lower 2.0 > upper 1.0"),
        ([[1.0], [1.0]], [0.0, np.nan], [1.0, 1.0], "row 1: bound is NaN"),
        ([[1.0]], [np.inf], [np.inf], "row 0: lower bound is +inf"),
        ([[1.0]], [-np.inf], [-np.inf], "row 0: upper bound is -inf"),
        ([[1.0, 2.0]], [0.0, 1.0], [1.0, 2.0], "A has 1 rows"),
    ],
)
def test_bad_levels_raise_invalid_level_naming_the_row(A, lower, upper, message):
    with pytest.raises(InvalidLevel, match=re.escape(message)) as info:
        Level(A, lower, upper, name="bad")
    assert isinstance(info.value, WbqpError)
    assert "'bad'" in str(info.value)


def test_level_is_immutable():
    level = Level.equality(np.eye(2), [1.0, 2.0])
    with pytest.raises(ValueError):
        level.A[0, 0] = 5.0
