"""The tick's caches change nothing: memoised sequencer rows, merged hard rows, task caches."""

import numpy as np
import pytest

from tests.helpers import make_state
from wbqp.constraints import ContactDomain, FingerDistance, JointLimits, ObjectClearance
from wbqp.control import Controller, TaskStack
from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.tasks import (
    ForceResidualTask,
    ManipulabilityTask,
    MomentResidualTask,
    ObjectPoseTask,
    PalmDistanceTask,
    PostureTask,
)

FORCES = [2.0, 2.0, 0.05, 0.05]


def case_stack(robot):
    q0 = case_start_configuration()
    return TaskStack(
        [
            ObjectPoseTask(50.0),
            ForceResidualTask(10.0),
            MomentResidualTask(20.0),
            [ManipulabilityTask(t, 0.0255) for t in robot.fingertips],
            [PalmDistanceTask("palm_A"), PalmDistanceTask("palm_B")],
            PostureTask(q0, 1.0),
        ],
        [
            JointLimits.band(robot, 110.0),
            FingerDistance(safety_distance=0.05),
            ObjectClearance(),
            ContactDomain(),
        ],
    )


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
        assert task.value(grasp, state) == w
        np.testing.assert_array_equal(rows.A[0, : planar_robot.nv], gradient)
        np.testing.assert_array_equal(rows.lower, task.gain * np.array([0.0255 - w]))
    for palm in planar_robot.palms:
        task = PalmDistanceTask(palm)
        first = task.compute_rows(grasp, state)
        again = task.compute_rows(grasp, state.replace())  # a fresh cache
        np.testing.assert_array_equal(first.A, again.A)
        np.testing.assert_array_equal(first.lower, again.lower)
    errors = grasp.object_pose_errors(state)
    errors[:] = 0.0  # callers get a copy of the cached errors
    assert np.any(grasp.object_pose_errors(state) != 0.0)
