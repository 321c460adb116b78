import math

import numpy as np
import pytest

from tests.conftest import Q_A, Q_B0
from tests.helpers import exchange_start
from wbqp.errors import InvalidInput
from wbqp.model.grasp import Grasp
from wbqp.tasks import ComTask, FrameTask, PositionBoxTask, RelativeFrameTask

from .frame_helpers import (
    assert_jacobian_matches,
    finite_difference,
    free_state,
    random_configuration,
    run_closed_loop,
)

INF = math.inf


def _sources(planar):
    if planar:
        return [FrameTask("tip_2"), RelativeFrameTask("palm_A", "palm_B"), ComTask()]
    return [
        FrameTask("Right_thumb_base", axes="local"),  # the box is in world axes all the same
        RelativeFrameTask("Left_thumb_base", "Right_thumb_base"),
        ComTask(),
    ]


@pytest.mark.parametrize("planar", [True, False])
def test_source_position_jacobians_match_finite_differences(planar_robot, alex, planar):
    robot = planar_robot if planar else alex
    grasp = Grasp(robot, [])
    rng = np.random.default_rng(51)
    for source in _sources(planar):
        for _ in range(3):
            state = free_state(grasp, random_configuration(robot, rng))
            J = source.position_jacobian(grasp, state)
            fd = finite_difference(lambda s, source=source: source.position(grasp, s), grasp, state)
            assert J.shape == (3, grasp.n)
            np.testing.assert_allclose(J, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))


def test_rows_are_velocity_dampers(planar_robot):
    grasp, state = exchange_start(planar_robot)  # with contacts: eta columns are zero
    source = FrameTask("tip_2")
    p = source.position(grasp, state)
    lower = np.array([p[0] - 0.01, -INF, p[2] + 0.2])  # z: outside, below the box
    upper = np.array([p[0] + 0.03, p[1] - 0.02, INF])  # y: outside, above the box
    box = PositionBoxTask(source, lower, upper, gain=40.0)
    assert box.inequality and box.name == "box_frame_tip_2"
    rows = box.compute_rows(grasp, state)
    J = source.position_jacobian(grasp, state)
    np.testing.assert_array_equal(rows.A, J)
    np.testing.assert_allclose(rows.lower, [-0.4, -INF, 8.0], atol=1e-12)
    np.testing.assert_allclose(rows.upper, [1.2, -0.8, INF], atol=1e-12)
    assert not rows.A[:, planar_robot.nv :].any()
    clipped = PositionBoxTask(source, lower, upper, gain=40.0, max_speed=0.5)
    rows = clipped.compute_rows(grasp, state)
    np.testing.assert_allclose(rows.lower, [-0.4, -INF, 0.5], atol=1e-12)
    np.testing.assert_allclose(rows.upper, [0.5, -0.5, INF], atol=1e-12)


def test_only_bounded_axes_give_rows(planar_robot):
    grasp = Grasp(planar_robot, [])
    state = free_state(grasp, np.concatenate([Q_A, Q_B0]))
    box = PositionBoxTask(ComTask(), [-INF, -1.0, -INF], [INF, 1.0, INF], gain=5.0)
    rows = box.compute_rows(grasp, state)
    c = ComTask().position(grasp, state)
    assert rows.A.shape == (1, grasp.n)
    np.testing.assert_allclose(rows.lower, [5.0 * (-1.0 - c[1])])
    np.testing.assert_allclose(rows.upper, [5.0 * (1.0 - c[1])])


def test_projection_error_and_activity(alex):
    grasp = Grasp(alex, [])
    rng = np.random.default_rng(52)
    for source in _sources(planar=False):
        state = free_state(grasp, random_configuration(alex, rng))
        p = source.position(grasp, state)
        inside = PositionBoxTask(source, p - 0.1, p + 0.1)
        assert not inside.is_active(grasp, state)
        np.testing.assert_array_equal(inside.compute_error(grasp, state), 0.0)
        assert not inside.compute_jacobian(grasp, state).any()
        # x below the box, y inside, z above: e = clip(p) - p, J on the x and z rows only
        outside = PositionBoxTask(
            source, p + np.array([0.05, -0.1, -0.2]), p + np.array([0.2, 0.1, -0.05])
        )
        assert outside.is_active(grasp, state)
        np.testing.assert_allclose(outside.compute_error(grasp, state), [0.05, 0.0, -0.05])
        J = outside.compute_jacobian(grasp, state)
        assert J[0].any() and not J[1].any() and J[2].any()
        assert_jacobian_matches(outside, grasp, state)


def test_closed_loop_keeps_a_fingertip_in_its_box(planar_robot):
    q0 = np.concatenate([Q_A, Q_B0])
    p0 = planar_robot.frame_position("tip_1", q0)
    face = p0[0] + 0.02
    task = FrameTask(
        "tip_1", (np.eye(3), p0 + np.array([0.05, 0.03, 0.0])), mask=(1, 1, 0, 0, 0, 0)
    )
    box = PositionBoxTask(FrameTask("tip_1"), [-INF] * 3, [face, INF, INF], gain=50.0)
    excess = []
    for grasp, state in run_closed_loop(planar_robot, [[box], [task]], q0, 400):
        excess.append(task.position(grasp, state)[0] - face)
    assert max(excess) < 1e-9  # never out of the box
    assert abs(excess[-1]) < 1e-6  # pressed against the face the target lies beyond
    error = task.compute_error(grasp, state)
    assert abs(error[1]) < 1e-6 and error[0] == pytest.approx(0.03, abs=1e-6)


def test_closed_loop_keeps_the_com_in_its_box(alex):
    rng = np.random.default_rng(53)
    mid = 0.5 * (alex.lower_limits + alex.upper_limits)
    q0 = mid + 0.2 * (alex.upper_limits - alex.lower_limits) * rng.uniform(-1, 1, alex.nq)
    grasp = Grasp(alex, [])
    c0 = ComTask().position(grasp, free_state(grasp, q0))
    reach = ComTask(c0 + np.array([0.0, 0.03, 0.0]), mask=(0, 1, 0))
    box = PositionBoxTask(ComTask(), c0 - 0.01, c0 + 0.01, gain=50.0)
    worst = 0.0
    for grasp, state in run_closed_loop(alex, [[box], [reach]], q0, 300):
        c = reach.position(grasp, state)
        worst = max(worst, float(np.max(c - (c0 + 0.01))), float(np.max((c0 - 0.01) - c)))
    assert worst < 1e-8
    assert reach.compute_error(grasp, state)[0] == pytest.approx(0.02, abs=1e-6)


def test_bad_input():
    source = FrameTask("tip_1")
    with pytest.raises(InvalidInput, match="source must be a task with position"):
        PositionBoxTask("tip_1", [0.0] * 3, [1.0] * 3)
    with pytest.raises(InvalidInput, match=r"box_frame_tip_1.lower must have shape \(3,\)"):
        PositionBoxTask(source, [0.0] * 2, [1.0] * 3)
    with pytest.raises(InvalidInput, match="upper must be finite or inf"):
        PositionBoxTask(source, [0.0] * 3, [1.0, -INF, 1.0])
    with pytest.raises(InvalidInput, match="lower must be finite or -inf"):
        PositionBoxTask(source, [0.0, np.nan, 0.0], [1.0] * 3)
    with pytest.raises(InvalidInput, match="lower > upper on axis y"):
        PositionBoxTask(source, [0.0, 2.0, 0.0], [1.0] * 3)
    with pytest.raises(InvalidInput, match="every bound is infinite"):
        PositionBoxTask(source, [-INF] * 3, [INF] * 3)
    with pytest.raises(InvalidInput, match="gain must be > 0"):
        PositionBoxTask(source, [0.0] * 3, [1.0] * 3, gain=0.0)
    with pytest.raises(InvalidInput, match="max_speed must be > 0"):
        PositionBoxTask(source, [0.0] * 3, [1.0] * 3, max_speed=0.0)
