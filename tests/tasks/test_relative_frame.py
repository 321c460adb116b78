import numpy as np
import pinocchio as pin
import pytest

from tests.conftest import Q_A, Q_B0
from tests.helpers import exchange_start
from wbqp.errors import InvalidInput, UnknownFrame
from wbqp.model.grasp import Grasp
from wbqp.tasks import FrameTask, RelativeFrameTask

from .frame_helpers import (
    assert_jacobian_matches,
    free_state,
    nearby_goal,
    random_configuration,
    rotation_away,
    run_closed_loop,
)


def _relative_pose(robot, frame, root, q):
    R_r, p_r = robot.frame_pose(root, q)
    R_f, p_f = robot.frame_pose(frame, q)
    return pin.SE3(R_r, p_r).actInv(pin.SE3(R_f, p_f))


def _far_cases(robot, grasp, frame, root, rng, count):
    for _ in range(count):
        state = free_state(grasp, random_configuration(robot, rng))
        pose = _relative_pose(robot, frame, root, state.q)
        target = (rotation_away(pose.rotation, rng), pose.translation + rng.normal(0, 0.2, 3))
        yield state, target


@pytest.mark.parametrize("axes", ["root", "local"])
@pytest.mark.parametrize(("frame", "root"), [("palm_A", "palm_B"), ("tip_1", "tip_3")])
def test_jacobian_matches_finite_differences_planar(planar_robot, frame, root, axes):
    grasp = Grasp(planar_robot, [])
    rng = np.random.default_rng(31)
    for state, target in _far_cases(planar_robot, grasp, frame, root, rng, 4):
        task = RelativeFrameTask(frame, root, target, axes=axes)
        assert np.linalg.norm(task.compute_error(grasp, state)[3:]) > 1.4
        assert_jacobian_matches(task, grasp, state)


@pytest.mark.parametrize("axes", ["root", "local"])
@pytest.mark.parametrize(
    ("frame", "root"),
    [("Left_thumb_base", "Right_thumb_base"), ("Right_index_anchor", "Left_thumb_anchor")],
)
def test_jacobian_matches_finite_differences_alex(alex, frame, root, axes):
    grasp = Grasp(alex, [])
    rng = np.random.default_rng(32)
    for state, target in _far_cases(alex, grasp, frame, root, rng, 3):
        task = RelativeFrameTask(frame, root, target, axes=axes, mask=(1, 0, 1, 1, 1, 0))
        assert_jacobian_matches(task, grasp, state)


def test_pose_and_errors_are_the_documented_formulas(alex):
    grasp = Grasp(alex, [])
    rng = np.random.default_rng(33)
    frame, root = "Left_thumb_base", "Right_thumb_base"
    for state, (R_t, p_t) in _far_cases(alex, grasp, frame, root, rng, 3):
        expected = _relative_pose(alex, frame, root, state.q)
        task = RelativeFrameTask(frame, root, (R_t, p_t))
        R, p = task.pose(grasp, state)
        np.testing.assert_allclose(R, expected.rotation, atol=1e-12)
        np.testing.assert_allclose(p, expected.translation, atol=1e-12)
        np.testing.assert_allclose(task.position(grasp, state), p, atol=0)
        e_root = task.compute_error(grasp, state)
        np.testing.assert_allclose(e_root[:3], p_t - p, atol=1e-12)
        np.testing.assert_allclose(e_root[3:], pin.log3(R_t @ R.T), atol=1e-9)
        local = RelativeFrameTask(frame, root, (R_t, p_t), axes="local")
        e_local = local.compute_error(grasp, state)
        np.testing.assert_allclose(e_local[:3], R.T @ (p_t - p), atol=1e-12)
        np.testing.assert_allclose(e_local[3:], pin.log3(R.T @ R_t), atol=1e-9)


def test_relative_to_a_fixed_frame_is_the_frame_task(planar_robot):
    grasp, state = exchange_start(planar_robot)  # with contacts: eta columns stay zero
    R, p = planar_robot.frame_pose("tip_2", state.q)
    target = (rotation_away(R, np.random.default_rng(3)), p + 0.1)
    for axes, frame_axes in (("root", "world"), ("local", "local")):
        relative = RelativeFrameTask("tip_2", "world", target, axes=axes)
        absolute = FrameTask("tip_2", target, axes=frame_axes)
        np.testing.assert_allclose(
            relative.compute_error(grasp, state), absolute.compute_error(grasp, state), atol=1e-14
        )
        J = relative.compute_jacobian(grasp, state)
        np.testing.assert_allclose(J, absolute.compute_jacobian(grasp, state), atol=1e-14)
        assert not J[:, planar_robot.nv :].any()


def test_target_from_configuration_gives_zero_error(planar_robot):
    grasp = Grasp(planar_robot, [])
    q = np.concatenate([Q_A, Q_B0])
    task = RelativeFrameTask("palm_A", "palm_B")
    task.set_target_from_configuration(planar_robot, q)
    np.testing.assert_allclose(task.compute_error(grasp, free_state(grasp, q)), 0.0, atol=1e-12)
    expected = _relative_pose(planar_robot, "palm_A", "palm_B", q)
    assert task.target.isApprox(expected, 1e-12)


def test_closed_loop_brings_the_palms_to_a_relative_pose(alex):
    rng = np.random.default_rng(34)
    mid = 0.5 * (alex.lower_limits + alex.upper_limits)
    q0 = mid + 0.2 * (alex.upper_limits - alex.lower_limits) * rng.uniform(-1, 1, alex.nq)
    goal = nearby_goal(alex, q0, rng)
    task = RelativeFrameTask("Left_thumb_base", "Right_thumb_base", axes="local")
    task.set_target_from_configuration(alex, goal)
    errors = [
        np.abs(task.compute_error(g, s)).max() for g, s in run_closed_loop(alex, [[task]], q0, 300)
    ]
    assert errors[0] > 0.05
    assert errors[-1] < 1e-6


def test_bad_input(planar_robot):
    grasp = Grasp(planar_robot, [])
    state = free_state(grasp, np.zeros(planar_robot.nq))
    with pytest.raises(InvalidInput, match="frame and root must differ"):
        RelativeFrameTask("palm_A", "palm_A")
    with pytest.raises(InvalidInput, match="root must be a frame name"):
        RelativeFrameTask("palm_A", None)
    with pytest.raises(InvalidInput, match="axes must be one of root, local; got 'world'"):
        RelativeFrameTask("palm_A", "palm_B", axes="world")
    with pytest.raises(InvalidInput, match="mask must have 6 entries"):
        RelativeFrameTask("palm_A", "palm_B", mask=[True] * 7)
    with pytest.raises(UnknownFrame, match="palm_C"):
        RelativeFrameTask("palm_A", "palm_C", pin.SE3.Identity()).compute_error(grasp, state)
    with pytest.raises(UnknownFrame, match="palm_C"):
        RelativeFrameTask("palm_C", "palm_A", pin.SE3.Identity()).compute_jacobian(grasp, state)
