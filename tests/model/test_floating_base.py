"""Free-flyer roots: integration on SE(3), Jacobians over v, limits and posture on the joints."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbqp.constraints import JointLimits
from wbqp.control import Controller, TaskStack
from wbqp.errors import InvalidInput
from wbqp.model.erd import installed_urdfs
from wbqp.model.grasp import Grasp
from wbqp.model.robot import Robot
from wbqp.tasks import FingertipPositionTask, PostureTask

HANDS = ("left_wrist_yaw_link", "right_wrist_yaw_link")


@pytest.fixture(scope="module")
def humanoid() -> Robot:
    model = pin.buildModelFromUrdf(
        str(installed_urdfs()["g1_29dof_rev_1_0"]), pin.JointModelFreeFlyer()
    )
    return Robot(model, HANDS, name="g1")


def _random_q(robot: Robot, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = robot.neutral()
    qi = robot.scalar_joints[0]
    q[qi] = rng.uniform(robot.lower_limits[qi], robot.upper_limits[qi])
    q[:3] = rng.uniform(-1.0, 1.0, 3)
    quaternion = rng.standard_normal(4)
    q[3:7] = quaternion / np.linalg.norm(quaternion)
    return q


def test_sizes(humanoid: Robot) -> None:
    assert humanoid.has_floating_base
    assert (humanoid.nq, humanoid.nv) == (36, 35)
    assert humanoid.scalar_joints[0].size == 29
    assert humanoid.scalar_joints[0][0] == 7 and humanoid.scalar_joints[1][0] == 6
    assert np.all(np.isinf(humanoid.lower_limits[:7]))


@pytest.mark.parametrize("seed", [0, 1])
def test_integrate_and_difference_are_inverse(humanoid: Robot, seed: int) -> None:
    q = _random_q(humanoid, seed)
    v = np.random.default_rng(seed + 10).standard_normal(humanoid.nv)
    q1 = humanoid.integrate(q, v, 0.1)
    assert np.linalg.norm(q1[3:7]) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(humanoid.difference(q, q1), 0.1 * v, atol=1e-12)
    np.testing.assert_allclose(
        q1, pin.integrate(humanoid.model, q, 0.1 * v), atol=0.0
    )  # exactly pinocchio's


@pytest.mark.parametrize("seed", [2, 3])
def test_frame_jacobian_matches_finite_differences_on_the_manifold(
    humanoid: Robot, seed: int
) -> None:
    """Columns of J against central differences q (+) (+-h e_k), free-flyer columns included."""
    q = _random_q(humanoid, seed)
    frame = HANDS[0]
    J = humanoid.frame_jacobian(frame, q)
    h = 1e-6
    for k in range(humanoid.nv):
        e = np.zeros(humanoid.nv)
        e[k] = h
        R_plus, p_plus = humanoid.frame_pose(frame, humanoid.integrate(q, e))
        R_minus, p_minus = humanoid.frame_pose(frame, humanoid.integrate(q, -e))
        np.testing.assert_allclose((p_plus - p_minus) / (2 * h), J[:3, k], atol=1e-7)
        np.testing.assert_allclose(pin.log3(R_plus @ R_minus.T) / (2 * h), J[3:, k], atol=1e-7)


def test_limits_and_posture_act_on_the_joints_only(humanoid: Robot) -> None:
    grasp = Grasp(humanoid, [])
    q = _random_q(humanoid, 4)
    from wbqp.model.state import SystemState

    state = SystemState(q, np.zeros((0, 5)), np.zeros(0))
    rows = JointLimits().compute_rows(grasp, state, 0.01)
    assert rows.A.shape == (29, 35)
    assert np.all(rows.A[:, :6] == 0.0)
    posture = PostureTask(humanoid.neutral())
    error = posture.compute_error(grasp, state)
    J = posture.compute_jacobian(grasp, state)
    assert error.shape == (29,) and J.shape == (29, 35)
    np.testing.assert_allclose(error, humanoid.neutral()[7:] - q[7:], atol=1e-15)


def test_ik_moves_the_free_base_and_keeps_limits(humanoid: Robot) -> None:
    q0 = humanoid.neutral()
    tip = HANDS[0]
    target = humanoid.frame_position(tip, q0) + np.array([0.3, 0.1, 0.2])  # beyond the arm
    stack = TaskStack([FingertipPositionTask(tip, target), PostureTask(q0)], [JointLimits()])
    ctrl = Controller(Grasp(humanoid, []), stack, dt=0.01)
    ctrl.reset(q0)
    for _ in range(300):
        command = ctrl.step()
        assert command.diagnostics.status.startswith("solved")
    q = command.q
    assert np.linalg.norm(humanoid.frame_position(tip, q) - target) < 1e-6
    assert np.linalg.norm(q[3:7]) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(q[:3]) > 0.01  # the root moved: the target is out of the arm's reach
    qi = humanoid.scalar_joints[0]
    assert np.all(q[qi] >= humanoid.lower_limits[qi] - 1e-9)
    assert np.all(q[qi] <= humanoid.upper_limits[qi] + 1e-9)


def test_bad_quaternion_is_refused(humanoid: Robot) -> None:
    q = humanoid.neutral()
    q[3:7] = [0.0, 0.0, 0.0, 2.0]
    ctrl = Controller(Grasp(humanoid, []), TaskStack([PostureTask(q)]), dt=0.01)
    with pytest.raises(InvalidInput, match="quaternion"):
        ctrl.reset(q)


def test_projection_law_refuses_a_free_flyer(humanoid: Robot) -> None:
    with pytest.raises(InvalidInput, match="nq == nv"):
        Controller(
            Grasp(humanoid, []), TaskStack([PostureTask(humanoid.neutral())]), solver="projection"
        )


def test_manipulabilities_fall_back_to_one_query_per_frame_on_a_free_flyer(humanoid: Robot) -> None:
    """The batch needs 1-DOF joints: the free flyer's chains take ``manipulability``."""
    humanoid.update(_random_q(humanoid, 5))
    assert humanoid._plan(HANDS[0], (0, 1, 2)).multi_dof_joint is not None
    values = humanoid.manipulabilities(HANDS, (0, 1, 2))
    assert values == [humanoid.manipulability(h, (0, 1, 2)) for h in HANDS]
    assert min(values) > 0.0
