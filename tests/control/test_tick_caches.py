"""The tick's caches change nothing: memoised sequencer rows, merged hard rows, task caches."""

import numpy as np
import pytest

from tests.helpers import make_state
from wbqp.control import Controller, TaskStack
from wbqp.control.exchange import build_stack
from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.scenario import load_scenario
from wbqp.tasks import ManipulabilityTask, ObjectPoseTask, PalmDistanceTask

FORCES = [2.0, 2.0, 0.05, 0.05]


def case_stack(robot):
    """The object-exchange stack (every task and constraint) with the default parameters."""
    return build_stack(load_scenario("object_exchange"), robot)


def run(robot, solver, integrator, ticks, uncached=False):
    grasp = case_grasp(robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    ctrl = Controller(grasp, case_stack(robot), solver=solver, integrator=integrator)
    if uncached:  # every sequencer query evaluated afresh on its own state, as before
        ctrl._rows_of = lambda x, tag, compute: compute(ctrl._state_of(x))
        ctrl.stack.solver_levels = ctrl.stack.build_levels
    ctrl.reset(case_start_configuration(), forces=FORCES)
    return np.array([ctrl.step().q for _ in range(ticks)])


@pytest.mark.parametrize(("solver", "integrator"), [("projection", "euler"), ("hqp", "euler")])
def test_memoised_rows_and_merged_hard_rows_change_nothing(planar_robot, solver, integrator):
    cached = run(planar_robot, solver, integrator, 15)
    fresh = run(planar_robot, solver, integrator, 15, uncached=True)
    np.testing.assert_allclose(cached, fresh, rtol=0, atol=1e-12)


def test_solver_levels_stack_the_build_levels_rows(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    stack = case_stack(planar_robot)
    state = make_state(grasp, case_start_configuration())
    levels, hard = stack.build_levels(grasp, state)
    merged_levels, merged = stack.solver_levels(grasp, state)
    assert [lv.name for lv in levels] == [lv.name for lv in merged_levels]
    for a, b in zip(levels, merged_levels):
        np.testing.assert_array_equal(a.A, b.A)
        np.testing.assert_array_equal(a.lower, b.lower)
    assert len(merged) == 1
    np.testing.assert_array_equal(merged[0].A, np.vstack([h.A for h in hard]))
    np.testing.assert_array_equal(merged[0].lower, np.concatenate([h.lower for h in hard]))
    np.testing.assert_array_equal(merged[0].upper, np.concatenate([h.upper for h in hard]))


def test_task_caches_match_the_robot_queries(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    state = make_state(grasp, case_start_configuration())
    for tip in planar_robot.fingertips:
        task = ManipulabilityTask(tip, 0.0255)
        rows = task.compute_rows(grasp, state)
        planar_robot.update(state.q)
        w = planar_robot.manipulability(tip, (0, 1))
        gradient = planar_robot.manipulability_gradient(tip, (0, 1))
        # the task reads the vectorised pass over every fingertip (Robot._manipulability_batch):
        # the same formulas with other summation orders, so equal to round-off, not bitwise
        assert task.value(grasp, state) == pytest.approx(w, rel=1e-14)
        np.testing.assert_allclose(rows.A[0, : planar_robot.nv], gradient, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(rows.lower, task.gain * np.array([0.0255 - w]), rtol=1e-12)
        np.testing.assert_array_equal(rows.A[0, planar_robot.nv :], 0.0)
    for palm in planar_robot.palms:
        task = PalmDistanceTask(palm)
        first = task.compute_rows(grasp, state)
        again = task.compute_rows(grasp, state.replace())  # a fresh cache
        np.testing.assert_array_equal(first.A, again.A)
        np.testing.assert_array_equal(first.lower, again.lower)
    errors = grasp.object_pose_errors(state)
    errors[:] = 0.0  # callers get a copy of the cached errors
    assert np.any(grasp.object_pose_errors(state) != 0.0)


def test_solver_levels_are_checked_views_that_fall_back_to_the_validating_constructor(
    planar_robot,
):
    from wbqp.errors import InvalidLevel
    from wbqp.hierarchy import Level
    from wbqp.tasks.base import Task, TaskRows

    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    stack = case_stack(planar_robot)
    state = make_state(grasp, case_start_configuration())
    levels, hard = stack.solver_levels(grasp, state)
    for lv in [*levels, *hard]:
        ref = Level(lv.A, lv.lower, lv.upper, name=lv.name)  # the validating constructor
        assert not lv.A.flags.writeable and not lv.lower.flags.writeable
        np.testing.assert_array_equal(lv.is_equality, ref.is_equality)
        np.testing.assert_array_equal(lv.equality_rows, ref.equality_rows)
        np.testing.assert_array_equal(lv.inequality_rows, ref.inequality_rows)
        assert (lv.m, lv.n, lv.name) == (ref.m, ref.n, ref.name)

    class Broken(Task):
        def __init__(self, A, lower, upper):
            super().__init__("broken")
            self.rows = TaskRows(np.asarray(A), np.asarray(lower), np.asarray(upper))

        def compute_error(self, grasp, state):
            raise NotImplementedError

        def compute_jacobian(self, grasp, state):
            raise NotImplementedError

        def compute_rows(self, grasp, state):
            return self.rows

    n = grasp.n
    bad_rows = [
        (np.full((1, n), np.nan), np.zeros(1), np.zeros(1), "not finite"),
        (np.full((1, n), np.inf), np.zeros(1), np.zeros(1), "not finite"),
        (np.ones((1, n)), np.full(1, np.nan), np.zeros(1), "NaN"),
        (np.ones((1, n)), np.full(1, np.inf), np.full(1, np.inf), r"\+inf"),
        (np.ones((1, n)), np.full(1, -np.inf), np.full(1, -np.inf), "-inf"),
        (np.ones((1, n)), np.ones(1), np.zeros(1), "lower"),
        (np.ones((1, n)), np.zeros(2), np.zeros(2), "rows"),
    ]
    for A, lower, upper, message in bad_rows:
        broken = TaskStack([ObjectPoseTask(50.0), Broken(A, lower, upper)])
        with pytest.raises(InvalidLevel, match=message):
            broken.solver_levels(grasp, state.replace())
    # integer rows are not trusted as they are: the validating constructor converts them
    ints = TaskStack([ObjectPoseTask(50.0), Broken(np.ones((1, n), dtype=int), [0], [1])])
    levels, _ = ints.solver_levels(grasp, state.replace())
    assert levels[1].A.dtype == np.float64
