"""The frame tasks on a coupled robot (Alex's profile) and on a floating base (free flyer)."""

import inspect
import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbqp.errors import UnknownRobot
from wbqp.model.grasp import Grasp
from wbqp.model.robot import Robot
from wbqp.tasks import ComTask, FrameTask, PositionBoxTask, RelativeFrameTask

from .conftest import ALEX_FINGERTIPS, alex_urdf
from .frame_helpers import (
    assert_jacobian_matches,
    finite_difference,
    free_state,
    random_configuration,
    rotation_away,
)


@pytest.fixture(scope="module")
def coupled_alex():
    """Alex from its profile: finger couplings, neck locked (controller nq < model nq)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # its broken mimic tags
            robot = Robot.load("alex_psyonic_hands")
    except UnknownRobot:
        pytest.skip("no alex_psyonic_hands profile or example-robot-data")
    if robot.nv == robot.model.nv:
        pytest.skip("this Robot has no coupling yet")
    return robot


@pytest.fixture(scope="module")
def floating_alex():
    """Alex on a free-flyer root (nq = nv + 1)."""
    path = alex_urdf()
    if path is None or "free_flyer" not in inspect.signature(Robot.from_urdf).parameters:
        pytest.skip("no example-robot-data, or Robot.from_urdf has no free_flyer yet")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return Robot.from_urdf(
            path, fingertips=ALEX_FINGERTIPS, load_collision=False, free_flyer=True
        )


def _tasks(robot, state, rng):
    R, p = robot.frame_pose("Left_index_anchor", state.q)
    far = (rotation_away(R, rng), p + rng.normal(scale=0.2, size=3))
    return [
        FrameTask("Left_index_anchor", far),
        FrameTask("Left_index_anchor", far, axes="local", mask=(1, 1, 1, 0, 1, 1)),
        RelativeFrameTask("Left_index_anchor", "Right_thumb_base", far),
        RelativeFrameTask("Left_index_anchor", "Right_thumb_base", far, axes="local"),
        ComTask(rng.normal(size=3)),
    ]


def _check_all(robot, configurations, rng):
    grasp = Grasp(robot, [])
    for q in configurations:
        state = free_state(grasp, q)
        tasks = _tasks(robot, state, rng)
        for task in tasks:
            assert_jacobian_matches(task, grasp, state)
        for source in tasks[::2]:  # each source type under a box
            p = source.position(grasp, state)
            box = PositionBoxTask(source, p + 0.01, p + 0.1)
            assert_jacobian_matches(box, grasp, state)
            fd = finite_difference(lambda s, source=source: source.position(grasp, s), grasp, state)
            np.testing.assert_allclose(source.position_jacobian(grasp, state), fd, atol=1e-7)


def test_jacobians_on_a_coupled_robot(coupled_alex):
    rng = np.random.default_rng(61)
    robot = coupled_alex
    _check_all(robot, [random_configuration(robot, rng) for _ in range(2)], rng)
    # the CoM is that of the model at the coupled configuration
    grasp = Grasp(robot, [])
    q = random_configuration(robot, rng)
    c = ComTask().position(grasp, free_state(grasp, q))
    expected = pin.centerOfMass(robot.model, robot.model.createData(), robot.model_configuration(q))
    np.testing.assert_allclose(c, expected, atol=1e-14)


def test_jacobians_on_a_floating_base(floating_alex):
    rng = np.random.default_rng(62)
    robot = floating_alex
    assert robot.nq == robot.nv + 1
    configurations = [
        robot.integrate(robot.neutral(), rng.normal(scale=0.5, size=robot.nv)) for _ in range(2)
    ]
    _check_all(robot, configurations, rng)
