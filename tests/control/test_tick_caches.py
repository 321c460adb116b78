"""The tick's caches change nothing: memoised sequencer rows, merged hard rows, task caches."""

import numpy as np
import pytest

from tests.helpers import FixedRows, make_state
from wbqp.control import Controller, TaskStack
from wbqp.control.build import build_stack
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
        broken = TaskStack([ObjectPoseTask(50.0), FixedRows("broken", A, lower, upper)])
        with pytest.raises(InvalidLevel, match=message):
            broken.solver_levels(grasp, state.replace())
    # integer rows are not trusted as they are: the validating constructor converts them
    ints = TaskStack(
        [ObjectPoseTask(50.0), FixedRows("ints", np.ones((1, n), dtype=int), [0], [1])]
    )
    levels, _ = ints.solver_levels(grasp, state.replace())
    assert levels[1].A.dtype == np.float64


def moving_reference_run(robot, ticks, carry=True):
    """Ticks with a new object reference before each (as the PyBullet object feedback does)."""
    grasp = case_grasp(robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    ctrl = Controller(grasp, case_stack(robot), solver="hqp")
    ctrl.reset(case_start_configuration(), forces=FORCES)
    if not carry:  # every cache entry dropped with the reference, as before
        ctrl.set_object_reference = lambda R, p, v=None: setattr(
            ctrl, "_state", ctrl.state.replace(object_rotation=R, object_position=p,
                                               object_velocity=np.zeros(6) if v is None else v)
        )  # fmt: skip
    R0, p0 = ctrl.state.object_rotation.copy(), ctrl.state.object_position.copy()
    qs = []
    for k in range(ticks):
        ctrl.step()
        ctrl.stack.solver_levels(ctrl.grasp, ctrl.state)  # fills the caches, as a record row does
        yaw = 2e-3 * (k + 1)  # a reference that moves enough to change every object-pose row
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R0
        p = p0 + (k + 1) * np.array([1e-4, -5e-5, 0.0])
        ctrl.set_object_reference(R, p, np.array([1e-3, 0.0, 0.0, 0.0, 0.0, 0.02]))
        qs.append(np.concatenate([ctrl.state.q, ctrl.state.eta.ravel()]))
    return np.array(qs)


def test_object_reference_changes_keep_only_object_free_caches(planar_robot):
    carried = moving_reference_run(planar_robot, 12)
    fresh = moving_reference_run(planar_robot, 12, carry=False)
    assert np.ptp(carried[:, 0]) > 1e-4  # the robot follows the moving reference
    np.testing.assert_allclose(carried, fresh, rtol=0, atol=1e-12)


def test_with_object_reference_carries_what_a_fresh_state_recomputes(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    stack = case_stack(planar_robot)
    state = make_state(grasp, case_start_configuration())
    stack.solver_levels(grasp, state)  # fills every cache of a tick
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    p, v = np.array([0.01, -0.02, 0.0]), np.full(6, 0.1)
    moved = state.with_object_reference(R, p, v)
    carried = dict(moved.cache)
    assert {"grasp", "residual_vectors"} <= carried.keys()
    assert "object_pose_errors" not in carried  # depends on the reference: dropped
    assert len(carried) < len(state.cache)
    fresh = state.replace(object_rotation=R, object_position=p, object_velocity=v)
    stack.solver_levels(grasp, fresh)
    for key, (owner, value, object_free) in carried.items():
        assert object_free and fresh.cache[key][0] is owner
        assert_same(value, fresh.cache[key][1], key)
    np.testing.assert_array_equal(moved.object_rotation, R)
    assert moved.time == state.time and moved.q is state.q


def assert_same(a, b, where):
    """Equal values, recursively through containers, dataclasses and objects' attributes."""
    if a is b:  # one object (e.g. the robot a cached value refers to)
        return
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif hasattr(a, "__dict__") or hasattr(a, "__slots__"):
        assert type(a) is type(b), where
        names = set(getattr(a, "__dict__", {})) | set(getattr(type(a), "__slots__", ()))
        assert names, where
        for name in names:
            if name.startswith("__"):
                continue
            assert_same(getattr(a, name), getattr(b, name), f"{where}.{name}")
    else:
        assert a == b or (a != a and b != b), where
