"""Hierarchy levels and solves at random (wbqp/hierarchy/level.py, wbqp.hierarchy.solve).

A level built from random ``A``, ``lower``, ``upper`` is either valid, and then its rows are
classified and its violation is the distance to the bounds, or refused with
:class:`~wbqp.errors.InvalidLevel` naming the row; nothing else escapes. A small hierarchy
whose hard rows and first level are met at a known point ``x0`` is solved to a finite ``x``
that meets the hard rows and the first level, and is no worse than ``x0`` on the second
level (``x0`` is among the first level's optima: strict priority).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from wbqp.errors import InvalidLevel
from wbqp.hierarchy import Level, solve

# entries: finite numbers, the infinities and NaN (bounds may be infinite on one side)
ENTRIES = st.one_of(
    st.floats(-1e3, 1e3),
    st.sampled_from((np.inf, -np.inf, np.nan, 0.0, -0.0)),
)
SIZES = st.integers(0, 4)


@st.composite
def level_inputs(draw):
    """``(A, lower, upper)``: mostly consistent shapes, sometimes not; any entries."""
    m, n = draw(SIZES), draw(st.integers(0, 4))
    finite_A = draw(st.booleans())
    A = draw(hnp.arrays(np.float64, (m, n), elements=st.floats(-1e3, 1e3) if finite_A else ENTRIES))
    lower = draw(hnp.arrays(np.float64, draw(bound_shapes(m)), elements=ENTRIES))
    if draw(st.booleans()):  # often a valid interval: upper = lower + a width >= 0
        width = draw(st.one_of(st.just(0.0), st.floats(0.0, 10.0), st.just(np.inf)))
        with np.errstate(invalid="ignore"):  # -inf + inf: a NaN upper bound, refused
            upper = np.array(lower + width)
    else:
        upper = draw(hnp.arrays(np.float64, draw(bound_shapes(m)), elements=ENTRIES))
    return A, lower, upper


def bound_shapes(m):
    return st.one_of(st.just((m,)), st.just((m,)), hnp.array_shapes(min_dims=0, max_dims=2))


def expected_problem(A, lower, upper):
    """The row a valid level would be refused for (None: it is valid), from the docstring."""
    A2 = np.array(A, dtype=float, ndmin=2)
    lo, up = np.array(lower, dtype=float, ndmin=1), np.array(upper, dtype=float, ndmin=1)
    m = A2.shape[0]
    if A2.ndim != 2 or lo.ndim != 1 or up.ndim != 1 or len(lo) != m or len(up) != m:
        return "shape"
    if not np.isfinite(A2).all():
        return int(np.argwhere(~np.isfinite(A2))[0][0])
    bad = np.isnan(lo) | np.isnan(up) | (lo == np.inf) | (up == -np.inf) | (lo > up)
    return int(np.argmax(bad)) if bad.any() else None


@given(level_inputs())
def test_a_level_is_valid_or_refused_naming_the_row(inputs):
    A, lower, upper = inputs
    problem = expected_problem(A, lower, upper)
    event("refused" if problem is not None else "valid")
    if problem is not None:
        with pytest.raises(InvalidLevel) as info:
            Level(A, lower, upper, name="random")
        message = str(info.value)
        assert message.startswith("level 'random': ")
        if problem == "shape":
            assert "rows" in message or "2-D" in message
        else:
            assert f"row {problem}:" in message
        return
    level = Level(A, lower, upper, name="random")
    m = level.m
    assert level.A.shape == (m, np.array(A, ndmin=2).shape[1]) and len(level) == m
    np.testing.assert_array_equal(level.is_equality, level.lower == level.upper)
    rows = np.sort(np.concatenate([level.equality_rows, level.inequality_rows]))
    np.testing.assert_array_equal(rows, np.arange(m))
    assert not set(level.equality_rows) & set(level.inequality_rows)
    for array in (level.A, level.lower, level.upper, level.is_equality):
        assert not array.flags.writeable
    given_arrays = (A, lower, upper)
    kept = tuple(np.array(a, ndmin=k) for a, k in zip(given_arrays, (2, 1, 1)))
    for array in given_arrays:
        array[...] = 7.0  # the level holds copies
    for array, original in zip((level.A, level.lower, level.upper), kept):
        np.testing.assert_array_equal(array, original)


@given(level_inputs(), st.data())
def test_violation_is_the_distance_to_the_bounds(inputs, data):
    A, lower, upper = inputs
    if expected_problem(A, lower, upper) is not None:
        return
    level = Level(A, lower, upper)
    x = data.draw(hnp.arrays(np.float64, (level.n,), elements=st.floats(-10.0, 10.0)))
    v = level.violation(x)
    ax = level.A @ x
    assert v.shape == (level.m,) and np.all(v >= 0.0)
    inside = (level.lower <= ax) & (ax <= level.upper)
    np.testing.assert_array_equal(v == 0.0, inside)
    np.testing.assert_allclose(v, np.maximum(level.lower - ax, 0) + np.maximum(ax - level.upper, 0))
    assert level.violation_norm(x) == pytest.approx(float(np.linalg.norm(v)), rel=1e-15)


@given(
    st.integers(1, 4).flatmap(
        lambda n: st.tuples(
            hnp.arrays(np.float64, st.tuples(st.integers(0, 4), st.just(n)), elements=ENTRIES),
            hnp.arrays(np.float64, (n,), elements=ENTRIES),
        )
    )
)
def test_equality_and_one_sided_constructors(arrays):
    A, b = arrays
    b = b[: A.shape[0]] if A.shape[0] <= len(b) else np.resize(b, A.shape[0])
    try:
        level = Level.equality(A, b)
    except InvalidLevel:
        assert not (np.isfinite(A).all() and np.isfinite(b).all())
    else:
        assert level.is_equality.all() and len(level.inequality_rows) == 0
    try:
        one_sided = Level.inequality(A, lower=b)
    except InvalidLevel:
        assert not (np.isfinite(A).all() and not np.isnan(b).any() and (b < np.inf).all())
    else:
        assert not one_sided.is_equality.any()
        assert np.all(one_sided.upper == np.inf)


NOT_NUMERIC = st.one_of(
    st.text(alphabet="abc xyz", min_size=1, max_size=3),  # (numpy reads "1.5" as a number)
    st.just([[1.0], [1.0, 2.0]]),  # ragged
    st.sampled_from((1j, [1j], {"a": 1}, None)),
    st.integers(10**309, 10**400).map(lambda k: [k]),  # beyond a float
    st.integers(10**309, 10**400).map(lambda k: [-k]),
)


@given(st.sampled_from((0, 1, 2)), NOT_NUMERIC)
def test_non_numeric_input_is_an_invalid_level(which, value):
    """Strings, ragged lists, complex numbers, mappings, None, integers beyond float range."""
    args = [[[1.0]], [0.0], [1.0]]
    args[which] = value
    with pytest.raises(InvalidLevel, match=r"^level: "):
        Level(*args)


# -- solving random feasible hierarchies ------------------------------------------------------

GRID = st.integers(-4, 4).map(lambda k: k / 2)  # halves: exact degeneracies, no near ones


@st.composite
def rows_around(draw, n, x0, m_max):
    """Rows ``lower <= A x <= upper`` met at ``x0``: equalities, intervals, one-sided rows."""
    m = draw(st.integers(1, m_max))
    A = np.array([[draw(GRID) for _ in range(n)] for _ in range(m)])
    ax = A @ x0
    below = np.array([draw(st.sampled_from((0.0, 0.5, 1.0, np.inf))) for _ in range(m)])
    above = np.array([draw(st.sampled_from((0.0, 0.5, 1.0, np.inf))) for _ in range(m)])
    return A, ax - below, ax + above


@st.composite
def feasible_hierarchies(draw):
    n = draw(st.integers(1, 4))
    x0 = np.array([draw(GRID) for _ in range(n)])
    box = 2.0 + draw(st.sampled_from((0.0, 1.0, 3.0)))  # |x0| <= 2 < box
    constraints = [Level.box(n, -box, box, name="box")]
    if draw(st.booleans()):
        constraints.append(Level(*draw(rows_around(n, x0, 2)), name="hard"))
    first = Level(*draw(rows_around(n, x0, 3)), name="first")
    others = []
    for k in range(draw(st.integers(1, 2))):
        m = draw(st.integers(1, 3))
        A = np.array([[draw(GRID) for _ in range(n)] for _ in range(m)])
        b = np.array([draw(GRID) * 2 for _ in range(m)])
        others.append(Level.equality(A, b, name=f"level {k + 2}"))
    return x0, constraints, [first, *others]


@given(feasible_hierarchies())
def test_a_feasible_hierarchy_is_solved_within_its_hard_rows_and_priorities(problem):
    x0, constraints, levels = problem
    solution = solve(levels, constraints)
    x = solution.x
    assert x.shape == x0.shape and np.isfinite(x).all()
    for hard in constraints:
        assert hard.violation(x).max(initial=0.0) <= 1e-7, hard.name
    assert solution.constraint_violation <= 1e-7
    violations = [level.violation_norm(x) for level in levels]
    np.testing.assert_allclose(solution.violations, violations, atol=1e-12)
    np.testing.assert_array_equal(solution.met, solution.violations <= 1e-6)
    assert violations[0] <= 1e-7  # met at x0: met at the optimum
    assert violations[1] <= levels[1].violation_norm(x0) + 1e-7  # x0 is a first-level optimum
