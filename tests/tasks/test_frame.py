import numpy as np
import pinocchio as pin
import pytest

from tests.conftest import Q_A, Q_B0
from tests.helpers import exchange_start
from wbqp.errors import InvalidInput, UnknownFrame
from wbqp.model.grasp import Grasp
from wbqp.tasks import FrameTask

from .frame_helpers import (
    assert_jacobian_matches,
    free_state,
    nearby_goal,
    random_configuration,
    rotation_away,
    run_closed_loop,
)

PLANAR_FRAMES = ("tip_1", "palm_A", "tip_4")
ALEX_FRAMES = ("Left_thumb_base", "Right_thumb_base", "Right_index_anchor")


def _random_far_targets(robot, grasp, frame, rng, count):
    """(state, target) pairs with large orientation (1.5-2.8 rad) and position errors."""
    for _ in range(count):
        state = free_state(grasp, random_configuration(robot, rng))
        R, p = robot.frame_pose(frame, state.q)
        yield state, (rotation_away(R, rng), p + rng.normal(scale=0.3, size=3))


@pytest.mark.parametrize("axes", ["world", "local"])
@pytest.mark.parametrize("frame", PLANAR_FRAMES)
def test_jacobian_matches_finite_differences_planar(planar_robot, frame, axes):
    grasp = Grasp(planar_robot, [])
    rng = np.random.default_rng(11)
    for state, target in _random_far_targets(planar_robot, grasp, frame, rng, 4):
        task = FrameTask(frame, target, axes=axes)
        assert np.linalg.norm(task.compute_error(grasp, state)[3:]) > 1.4  # far from target
        assert_jacobian_matches(task, grasp, state)


@pytest.mark.parametrize("axes", ["world", "local"])
@pytest.mark.parametrize("frame", ALEX_FRAMES)
def test_jacobian_matches_finite_differences_alex(alex, frame, axes):
    grasp = Grasp(alex, [])
    rng = np.random.default_rng(12)
    for state, target in _random_far_targets(alex, grasp, frame, rng, 3):
        task = FrameTask(frame, target, axes=axes)
        assert np.linalg.norm(task.compute_error(grasp, state)[3:]) > 1.4
        assert_jacobian_matches(task, grasp, state)


def test_masked_jacobian_matches_finite_differences_alex(alex):
    grasp = Grasp(alex, [])
    rng = np.random.default_rng(13)
    for state, target in _random_far_targets(alex, grasp, "Left_thumb_base", rng, 2):
        task = FrameTask("Left_thumb_base", target, mask=(0, 1, 1, 1, 0, 1), axes="local")
        assert task.compute_error(grasp, state).shape == (4,)
        assert_jacobian_matches(task, grasp, state)


def test_contact_columns_are_zero(planar_robot):
    grasp, state = exchange_start(planar_robot)
    assert grasp.n > planar_robot.nv
    R, p = planar_robot.frame_pose("tip_2", state.q)
    task = FrameTask("tip_2", (rotation_away(R, np.random.default_rng(1)), p + 0.1), axes="local")
    J = task.compute_jacobian(grasp, state)
    assert J.shape == (6, grasp.n)
    assert not J[:, planar_robot.nv :].any()
    assert J[:, : planar_robot.nv].any()
    assert_jacobian_matches(task, grasp, state)


def test_errors_are_the_documented_formulas(alex):
    grasp = Grasp(alex, [])
    rng = np.random.default_rng(14)
    for state, (R_t, p_t) in _random_far_targets(alex, grasp, "Right_thumb_base", rng, 3):
        world = FrameTask("Right_thumb_base", (R_t, p_t)).compute_error(grasp, state)
        local = FrameTask("Right_thumb_base", (R_t, p_t), axes="local").compute_error(grasp, state)
        R, p = alex.frame_pose("Right_thumb_base", state.q)
        np.testing.assert_allclose(world[:3], p_t - p, atol=1e-15)
        np.testing.assert_allclose(world[3:], pin.log3(R_t @ R.T), atol=1e-9)
        np.testing.assert_allclose(local[:3], R.T @ (p_t - p), atol=1e-15)
        np.testing.assert_allclose(local[3:], pin.log3(R.T @ R_t), atol=1e-9)
        # the local orientation error is the world one in the frame's axes
        np.testing.assert_allclose(local[3:], R.T @ world[3:], atol=1e-9)


def test_mask_keeps_rows_in_order(planar_robot):
    grasp = Grasp(planar_robot, [])
    state = free_state(grasp, np.concatenate([Q_A, Q_B0]))
    R, p = planar_robot.frame_pose("palm_B", state.q)
    target = pin.SE3(rotation_away(R, np.random.default_rng(2)), p + 0.05)
    full = FrameTask("palm_B", target, gain=3.0, axes="local")
    planar = FrameTask("palm_B", target, gain=3.0, mask=(True, True, False, False, False, True))
    planar_local = FrameTask("palm_B", target, gain=3.0, mask=(1, 1, 0, 0, 0, 1), axes="local")
    keep = [0, 1, 5]
    np.testing.assert_array_equal(
        planar_local.compute_error(grasp, state), full.compute_error(grasp, state)[keep]
    )
    np.testing.assert_array_equal(
        planar_local.compute_jacobian(grasp, state), full.compute_jacobian(grasp, state)[keep]
    )
    assert planar.mask == (True, True, False, False, False, True)
    rows = planar.compute_rows(grasp, state)
    assert rows.is_equality and rows.A.shape == (3, grasp.n)
    np.testing.assert_allclose(rows.lower, 3.0 * planar.compute_error(grasp, state), atol=0)
    np.testing.assert_array_equal(rows.A, planar.compute_jacobian(grasp, state))


def test_target_api(planar_robot):
    grasp = Grasp(planar_robot, [])
    q = np.concatenate([Q_A, Q_B0])
    state = free_state(grasp, q)
    task = FrameTask("tip_3")
    assert task.target is None
    with pytest.raises(InvalidInput, match="no target"):
        task.compute_error(grasp, state)
    task.set_target_from_configuration(planar_robot, q)
    np.testing.assert_allclose(task.compute_error(grasp, state), 0.0, atol=1e-12)
    p = planar_robot.frame_position("tip_3", q)
    np.testing.assert_array_equal(task.target.translation, p)
    task.set_target(pin.SE3(np.eye(3), np.array([0.1, 0.2, 0.3])))
    np.testing.assert_allclose(task.compute_error(grasp, state)[:3], [0.1, 0.2, 0.3] - p)
    position = task.position(grasp, state)
    np.testing.assert_array_equal(position, p)
    np.testing.assert_array_equal(
        task.position_jacobian(grasp, state), planar_robot.frame_jacobian("tip_3", q)[:3]
    )


def test_closed_loop_reaches_a_6d_target_on_alex(alex):
    rng = np.random.default_rng(21)
    mid = 0.5 * (alex.lower_limits + alex.upper_limits)
    q0 = mid + 0.2 * (alex.upper_limits - alex.lower_limits) * rng.uniform(-1, 1, alex.nq)
    goal = nearby_goal(alex, q0, rng)
    task = FrameTask("Right_thumb_base", gain=10.0, axes="local")
    task.set_target_from_configuration(alex, goal)
    errors = [
        np.abs(task.compute_error(g, s)).max() for g, s in run_closed_loop(alex, [[task]], q0, 300)
    ]
    assert errors[0] > 0.05
    assert errors[-1] < 1e-6
    assert np.all(np.diff(errors) <= 1e-12)  # decays every tick


def test_closed_loop_reaches_a_planar_target(planar_robot):
    q0 = np.concatenate([Q_A, Q_B0])
    goal = nearby_goal(planar_robot, q0, np.random.default_rng(22), spread=0.3)
    task = FrameTask("tip_1", mask=(1, 1, 0, 0, 0, 1))
    task.set_target_from_configuration(planar_robot, goal)
    *_, (grasp, state) = run_closed_loop(planar_robot, [[task]], q0, 300)
    assert np.abs(task.compute_error(grasp, state)).max() < 1e-6


def test_bad_input(planar_robot):
    grasp = Grasp(planar_robot, [])
    state = free_state(grasp, np.zeros(planar_robot.nq))
    with pytest.raises(UnknownFrame, match="tip_9"):
        FrameTask("tip_9", (np.eye(3), np.zeros(3))).compute_error(grasp, state)
    with pytest.raises(InvalidInput, match="frame"):
        FrameTask(3)
    with pytest.raises(InvalidInput, match="mask must have 6 entries"):
        FrameTask("tip_1", mask=(1, 1, 1))
    with pytest.raises(InvalidInput, match="mask keeps no row"):
        FrameTask("tip_1", mask=(0,) * 6)
    with pytest.raises(InvalidInput, match="mask entries must be booleans"):
        FrameTask("tip_1", mask=(1, 2, 0, 0, 0, 0))
    with pytest.raises(InvalidInput, match="axes must be one of world, local; got 'body'"):
        FrameTask("tip_1", axes="body")
    with pytest.raises(InvalidInput, match=r"target must be a pinocchio\.SE3 or a pair"):
        FrameTask("tip_1", np.eye(4))
    with pytest.raises(InvalidInput, match="target rotation is not a rotation"):
        FrameTask("tip_1", (2.0 * np.eye(3), np.zeros(3)))
    with pytest.raises(InvalidInput, match="target rotation is not a rotation"):
        FrameTask("tip_1", (-np.eye(3), np.zeros(3)))
    with pytest.raises(InvalidInput, match="target position must have length 3"):
        FrameTask("tip_1", (np.eye(3), np.zeros(2)))
    with pytest.raises(InvalidInput, match="target position has a non-finite"):
        FrameTask("tip_1", (np.eye(3), [0.0, np.nan, 0.0]))
    with pytest.raises(InvalidInput, match="gain"):
        FrameTask("tip_1", gain=-1.0)
