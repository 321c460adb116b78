from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from tests.conftest import Q_A, Q_B0
from tests.helpers import exchange_start
from wbqp.errors import InvalidInput
from wbqp.model.grasp import Grasp
from wbqp.tasks import ComTask
from wbqp.tasks.com import _actuated, _model_q

from .frame_helpers import (
    assert_jacobian_matches,
    free_state,
    nearby_goal,
    random_configuration,
    run_closed_loop,
)


@pytest.mark.parametrize("mask", [(1, 1, 1), (True, False, True)])
def test_jacobian_matches_finite_differences(planar_robot, alex, mask):
    rng = np.random.default_rng(41)
    for robot in (planar_robot, alex):
        grasp = Grasp(robot, [])
        for _ in range(3):
            state = free_state(grasp, random_configuration(robot, rng))
            task = ComTask(rng.normal(size=3), mask=mask)
            assert_jacobian_matches(task, grasp, state)


def test_contact_columns_are_zero(planar_robot):
    grasp, state = exchange_start(planar_robot)
    task = ComTask(np.zeros(3))
    J = task.compute_jacobian(grasp, state)
    assert J.shape == (3, grasp.n) and not J[:, planar_robot.nv :].any()
    assert_jacobian_matches(task, grasp, state)


def test_com_is_pinocchio_s_and_leaves_the_robot_cache_alone(alex):
    grasp = Grasp(alex, [])
    rng = np.random.default_rng(42)
    q = random_configuration(alex, rng)
    state = free_state(grasp, q)
    q_robot = random_configuration(alex, rng)
    alex.update(q_robot)
    pose_before = alex.frame_pose("Left_thumb_base")
    task = ComTask([0.1, 0.2, 0.3], gain=4.0)
    c = task.position(grasp, state)
    np.testing.assert_allclose(c, pin.centerOfMass(alex.model, alex.model.createData(), q))
    np.testing.assert_allclose(task.compute_error(grasp, state), [0.1, 0.2, 0.3] - c, atol=0)
    rows = task.compute_rows(grasp, state)
    np.testing.assert_allclose(rows.lower, 4.0 * ([0.1, 0.2, 0.3] - c), atol=0)
    assert rows.is_equality
    # the robot's own kinematics are those of its last update, not of the task's q
    np.testing.assert_array_equal(alex.q, q_robot)
    for before, after in zip(pose_before, alex.frame_pose("Left_thumb_base")):
        np.testing.assert_array_equal(before, after)


def test_one_computation_per_state(planar_robot, monkeypatch):
    grasp = Grasp(planar_robot, [])
    state = free_state(grasp, np.concatenate([Q_A, Q_B0]))
    calls = []
    original = pin.jacobianCenterOfMass
    monkeypatch.setattr(pin, "jacobianCenterOfMass", lambda *a: calls.append(1) or original(*a))
    first, second = ComTask(np.zeros(3)), ComTask(np.ones(3), mask=(1, 1, 0), name="com_xy")
    first.compute_rows(grasp, state)
    second.compute_rows(grasp, state)
    first.compute_error(grasp, state)
    assert len(calls) == 1
    first.compute_error(grasp, state.replace())  # a new state computes again
    assert len(calls) == 2


def test_closed_loop_reaches_a_com_target(alex):
    rng = np.random.default_rng(43)
    mid = 0.5 * (alex.lower_limits + alex.upper_limits)
    q0 = mid + 0.2 * (alex.upper_limits - alex.lower_limits) * rng.uniform(-1, 1, alex.nq)
    task = ComTask(mask=(1, 1, 0))
    task.set_target_from_configuration(alex, nearby_goal(alex, q0, rng))
    errors = [
        np.abs(task.compute_error(g, s)).max() for g, s in run_closed_loop(alex, [[task]], q0, 300)
    ]
    assert errors[0] > 0.01
    assert errors[-1] < 1e-6


def test_model_coordinate_fallbacks():
    q = np.array([0.1, 0.2])
    J = np.arange(6.0).reshape(3, 2)
    bare = SimpleNamespace()  # a robot from before the coordinate API: q and J as they are
    assert _model_q(bare, q) is not None
    np.testing.assert_array_equal(_model_q(bare, q), q)
    assert _actuated(bare, J) is J
    coupled = SimpleNamespace(
        model_configuration=lambda q: np.array([q[0], 2.0 * q[0] + 1.0, q[1]]),
        actuated_columns=lambda J: J[:, :2] + np.outer(J[:, 1], [2.0, 0.0]),
    )
    np.testing.assert_array_equal(_model_q(coupled, q), [0.1, 1.2, 0.2])
    np.testing.assert_array_equal(_actuated(coupled, np.ones((3, 3))), np.full((3, 2), [3.0, 1.0]))


def test_bad_input(planar_robot):
    with pytest.raises(InvalidInput, match=r"com\.target must have length 3"):
        ComTask([0.0, 0.0])
    with pytest.raises(InvalidInput, match=r"com\.mask must have 3 entries"):
        ComTask(mask=(1, 1, 1, 1, 1, 1))
    with pytest.raises(InvalidInput, match=r"com_z\.mask keeps no row"):
        ComTask(mask=(False, False, False), name="com_z")
    grasp = Grasp(planar_robot, [])
    with pytest.raises(InvalidInput, match="no target"):
        ComTask().compute_error(grasp, free_state(grasp, np.zeros(planar_robot.nq)))
