"""The stack's one-pass level building equals the straightforward per-level formulas."""

import itertools

import numpy as np
import pytest

from tests.helpers import FixedRows, exchange_start
from wbqp.control import TaskStack
from wbqp.control.build import build_stack
from wbqp.control.stack import _row_classes, _stack_rows
from wbqp.errors import InvalidLevel
from wbqp.hierarchy import HierarchySolver, Level
from wbqp.hierarchy.cascade import stacked_rows
from wbqp.scenario import load_scenario
from wbqp.tasks import ObjectPoseTask
from wbqp.tasks.base import TaskRows

SPECIAL = [-np.inf, -1e308, -1.0, -0.0, 0.0, 1.0, 1e308, np.inf, np.nan]


def assert_same_levels(levels, reference):
    """Same rows, names and classes as ``Level(...)`` (the validating constructor) gives."""
    assert len(levels) == len(reference)
    for lv, ref in zip(levels, reference):
        assert lv.name == ref.name
        np.testing.assert_array_equal(lv.A, ref.A)
        np.testing.assert_array_equal(lv.lower, ref.lower)
        np.testing.assert_array_equal(lv.upper, ref.upper)
        np.testing.assert_array_equal(lv.is_equality, ref.is_equality)
        np.testing.assert_array_equal(lv.equality_rows, ref.equality_rows)
        np.testing.assert_array_equal(lv.inequality_rows, ref.inequality_rows)
        assert lv.equality_rows.dtype == ref.equality_rows.dtype == np.intp


@pytest.mark.parametrize("seed", range(5))
def test_row_classes_match_the_per_level_flatnonzero(seed):
    """Empty levels, all-equality and all-inequality levels, mixed ones."""
    rng = np.random.default_rng(seed)
    for _ in range(50):
        sizes = rng.integers(0, 5, int(rng.integers(1, 7)))
        ends = np.cumsum(sizes).tolist()
        eq = rng.random(ends[-1]) < rng.random()
        starts = [0, *ends]
        for k, (is_eq, eq_rows, in_rows) in enumerate(_row_classes(eq, ends)):
            part = eq[starts[k] : starts[k + 1]]
            np.testing.assert_array_equal(is_eq, part)
            np.testing.assert_array_equal(eq_rows, np.flatnonzero(part))
            np.testing.assert_array_equal(in_rows, np.flatnonzero(~part))
            assert not (is_eq.flags.writeable or eq_rows.flags.writeable)
            assert not in_rows.flags.writeable


def test_stacked_checks_accept_exactly_the_rows_level_accepts():
    """Every pair of special bounds, and non-finite entries of ``A``."""
    n = 3
    for lo, up in itertools.product(SPECIAL, repeat=2):
        A, lower, upper = np.ones((1, n)), np.array([lo]), np.array([up])
        try:
            Level(A, lower, upper)
        except InvalidLevel:
            valid = False
        else:
            valid = True
        assert (_stack_rows([TaskRows(A, lower, upper)], n) is not None) == valid, (lo, up)
    for bad in (np.nan, np.inf, -np.inf):
        A = np.ones((2, n))
        A[1, 2] = bad
        assert _stack_rows([TaskRows(A, np.zeros(2), np.ones(2))], n) is None


def test_stacked_rows_are_read_only_copies():
    A, lower = np.ones((2, 3)), np.zeros(2)
    stacked = _stack_rows([TaskRows(A, lower, lower), TaskRows(A[:1], lower[:1], lower[:1])], 3)
    assert stacked is not None
    A_all, lo_all, up_all, sizes, owners = stacked
    assert sizes == [2, 1] and A_all.shape == (3, 3)
    assert not (A_all.flags.writeable or lo_all.flags.writeable or up_all.flags.writeable)
    assert all(view.base is owner for view, owner in zip((A_all, lo_all, up_all), owners))
    assert A.flags.writeable  # the task's own arrays are left alone


def test_classes_are_reused_only_while_the_equality_rows_are_the_same(planar_robot):
    grasp, state = exchange_start(planar_robot)
    n = grasp.n
    rows = FixedRows("rows", np.ones((3, n)), np.zeros(3), np.zeros(3))
    stack = TaskStack([ObjectPoseTask(50.0), rows])
    patterns = [
        (np.zeros(3), np.zeros(3)),  # equalities
        (np.zeros(3), np.array([0.0, 1.0, np.inf])),  # one equality, two inequalities
        (np.array([-1.0, 0.0, 2.0]), np.array([0.0, 1.0, np.inf])),  # no equality
        (np.zeros(2), np.zeros(2)),  # fewer rows
    ]
    for lower, upper in patterns:
        rows.rows = TaskRows(np.ones((lower.size, n)), lower, upper)
        levels, hard = stack.solver_levels(grasp, state.replace())
        classes = stack._classes_memo
        rows.rows = TaskRows(np.full((lower.size, n), 2.0), lower + 1.0, upper + 1.0)
        again, _ = stack.solver_levels(grasp, state.replace())
        assert stack._classes_memo is classes  # same pattern: the classes are reused
        assert again[1].equality_rows is levels[1].equality_rows
        reference = [Level(lv.A, lv.lower, lv.upper, name=lv.name) for lv in again]
        assert_same_levels(again, reference)
        assert hard == []


def test_switches_rebuild_the_level_layout(planar_robot):
    """Disabled tasks and constraints leave the levels (names and rows) as build_levels has them."""
    grasp, state = exchange_start(planar_robot)
    stack = build_stack(load_scenario("object_exchange"), planar_robot)
    switches = [("posture", False), ("joint_limits", False), ("posture", True), (None, None)]
    for name, enabled in switches:
        if name is not None:
            stack.enable(name, enabled)
        merged, merged_hard = stack.solver_levels(grasp, state.replace())
        levels, hard = stack.build_levels(grasp, state.replace())
        assert [lv.name for lv in merged] == [lv.name for lv in levels]
        assert_same_levels(merged, levels)
        assert len(merged_hard) == 1
        np.testing.assert_array_equal(merged_hard[0].A, np.vstack([h.A for h in hard]))
        names = "+".join(c.name for c in stack.constraints if stack.is_enabled(c.name))
        assert merged_hard[0].name == names


def test_new_tasks_or_constraints_assigned_to_the_stack_rebuild_the_layout(planar_robot):
    grasp, state = exchange_start(planar_robot)
    stack = build_stack(load_scenario("object_exchange"), planar_robot)
    stack.solver_levels(grasp, state.replace())
    n = grasp.n
    replaced = FixedRows("posture", np.full((1, n), 7.0), np.zeros(1), np.zeros(1))
    stack.groups = tuple(
        tuple(replaced if t.name == "posture" else t for t in g) for g in stack.groups
    )
    stack.constraints = ()
    merged, merged_hard = stack.solver_levels(grasp, state.replace())
    levels, hard = stack.build_levels(grasp, state.replace())
    assert merged_hard == hard == []
    assert_same_levels(merged, levels)
    assert any(np.all(lv.A == 7.0) for lv in merged)


def test_shared_row_classes_cannot_be_made_writeable(planar_robot):
    grasp, state = exchange_start(planar_robot)
    stack = build_stack(load_scenario("object_exchange"), planar_robot)
    levels, hard = stack.solver_levels(grasp, state.replace())
    for level in [*levels, *hard]:
        for rows in (level.is_equality, level.equality_rows, level.inequality_rows):
            with pytest.raises(ValueError):
                rows.setflags(write=True)


def _unstacked(level):
    """``level`` as a level that does not know the stack its rows are in."""
    return Level._trusted(
        level.A, level.lower, level.upper, level.name,
        level.is_equality, level.equality_rows, level.inequality_rows,
    )  # fmt: skip


def test_the_solver_reads_the_stack_rows_where_they_are(planar_robot):
    """``stacked_rows``: views of the stack, equal to the concatenation; else None."""
    grasp, state = exchange_start(planar_robot)
    stack = build_stack(load_scenario("object_exchange"), planar_robot)
    levels, hard = stack.solver_levels(grasp, state.replace())
    rows = stacked_rows(levels, hard)
    assert rows is not None
    owner = vars(levels[0])["_stack"][0][0]
    for got, blocks, part in zip(rows, [levels] * 3 + [hard] * 3, ["A", "lower", "upper"] * 2):
        expected = np.concatenate([getattr(b, part) for b in blocks])
        assert got.tobytes() == expected.tobytes() and got.shape == expected.shape
        assert got.flags.c_contiguous and got.dtype == np.float64
    assert rows[0].base is owner and rows[3].base is owner
    assert stacked_rows(levels, []) is not None  # the levels alone are a run of the stack
    # not one run of one stack: a level of its own, out of order, another tick's, a gap
    assert stacked_rows([_unstacked(levels[0]), *levels[1:]], hard) is None
    assert stacked_rows([levels[1], levels[0], *levels[2:]], hard) is None
    again, again_hard = stack.solver_levels(grasp, state.replace())
    assert stacked_rows([*levels[:-1], again[-1]], hard) is None
    assert stacked_rows(levels, again_hard) is None
    assert stacked_rows(levels[:1] + levels[2:], hard) is None
    assert stacked_rows([], hard) is None


def test_a_solve_from_the_stack_is_the_solve_of_copied_rows(planar_robot):
    """The compiled solve gives the same bits whether it reads the stack or stacks again."""
    grasp, state = exchange_start(planar_robot)
    stack = build_stack(load_scenario("object_exchange"), planar_robot)
    levels, hard = stack.solver_levels(grasp, state.replace())
    owner = vars(levels[0])["_stack"][0]
    before = [array.copy() for array in owner]
    first, second = HierarchySolver(), HierarchySolver()
    a = first.solve(levels, hard)
    # the kernel reads the stack (writable, for its one signature) and writes nothing to it
    assert all(x.tobytes() == y.tobytes() for x, y in zip(owner, before))
    b = second.solve([_unstacked(lv) for lv in levels], [_unstacked(h) for h in hard])
    assert a.x.tobytes() == b.x.tobytes()
    assert a.violations.tobytes() == b.violations.tobytes()
