import numpy as np
import pytest

from tests.helpers import exchange_start, finite_difference, random_states
from wbqp.errors import InvalidInput
from wbqp.model.rotations import log3
from wbqp.tasks import (
    FingertipPositionTask,
    ForceResidualTask,
    ManipulabilityTask,
    MomentResidualTask,
    ObjectPoseTask,
    PalmDistanceTask,
    PostureTask,
)


@pytest.fixture(scope="module")
def exchange(planar_robot):
    return exchange_start(planar_robot)


def check_contract(task, grasp, state, rtol=1e-6):
    """edot = -J q~dot at fixed references: J = -de/dq~ by central differences."""
    J = task.compute_jacobian(grasp, state)
    fd = -finite_difference(lambda s: task.compute_error(grasp, s), grasp, state)
    assert J.shape == fd.shape
    np.testing.assert_allclose(J, fd, atol=rtol * max(1.0, np.abs(fd).max()))


TASKS = [
    lambda: ForceResidualTask(form="vector"),
    lambda: ForceResidualTask(form="scalar"),
    lambda: MomentResidualTask(form="vector"),
    lambda: MomentResidualTask(form="scalar", moment_scale=1.0),
    lambda: ManipulabilityTask("tip_1", 0.0255),
    lambda: ManipulabilityTask("tip_3", 0.066),
    lambda: PalmDistanceTask("palm_A"),
    lambda: PalmDistanceTask("palm_B", (0.2, 0.15, 0.5)),
    lambda: FingertipPositionTask("tip_3", [0.06, 0.04, 0.0], rows=(0, 1)),
    lambda: PostureTask(np.zeros(14)),
]


@pytest.mark.parametrize("make", TASKS)
def test_task_jacobians_match_finite_differences(exchange, make):
    grasp, state0 = exchange
    task = make()
    for state in random_states(grasp, state0, count=2, seed=5):
        check_contract(task, grasp, state)


def test_object_pose_task_jacobian(exchange):
    """J~ = G^T d(pose through chain)/dq~ where the orientation errors vanish."""
    grasp, state0 = exchange
    task = ObjectPoseTask()
    for state in random_states(grasp, state0, count=2, seed=9):
        gk = grasp.evaluate(state)
        x0 = grasp.pack(state)
        h = 1e-6
        rows = grasp.rows()
        for j in range(grasp.n):
            step = np.zeros(grasp.n)
            step[j] = h
            plus = grasp.evaluate(grasp.unpack(state, x0 + step)).contacts
            minus = grasp.evaluate(grasp.unpack(state, x0 - step)).contacts
            twist = np.concatenate(
                [
                    np.concatenate(
                        [
                            (a.position_object - b.position_object) / (2 * h),
                            log3(a.rotation_object @ b.rotation_object.T) / (2 * h),
                        ]
                    )
                    for a, b in zip(plus, minus)
                ]
            )
            mapped = np.concatenate(
                [gk.grasp_transpose[6 * r : 6 * r + 6] @ twist[6 * r : 6 * r + 6] for r in range(4)]
            )
            np.testing.assert_allclose(
                task.compute_jacobian(grasp, state)[:, j], mapped[rows], atol=1e-7
            )


def test_object_pose_rows_are_eq_12(exchange):
    grasp, state = exchange
    task = ObjectPoseTask(gain=7.0)
    rows = task.compute_rows(grasp, state)
    gk = grasp.evaluate(state)
    e = grasp.object_pose_errors(state)
    expected = np.concatenate(
        [gk.grasp_transpose[6 * r : 6 * r + 6] @ (7.0 * e[6 * r : 6 * r + 6]) for r in range(4)]
    )[grasp.rows()]
    np.testing.assert_allclose(rows.lower, expected, atol=1e-15)
    assert rows.is_equality
    assert rows.A.shape == (12, grasp.n)


def test_inequality_rows_and_activity(exchange):
    grasp, state = exchange
    w = ManipulabilityTask("tip_1", 0.0255).value(grasp, state)
    below = ManipulabilityTask("tip_1", w * 1.5, gain=3.0)
    above = ManipulabilityTask("tip_1", w * 0.5)
    assert below.is_active(grasp, state) and not above.is_active(grasp, state)
    rows = below.compute_rows(grasp, state)
    assert rows.lower[0] == pytest.approx(3.0 * 0.5 * w) and rows.upper[0] == np.inf
    palm = PalmDistanceTask("palm_A")
    assert palm.value(grasp, state) > 0  # the palm starts outside S
    assert not palm.is_active(grasp, state)


def test_residual_task_values(exchange):
    grasp, state = exchange
    eps_f, eps_m = grasp.residuals(state, 0.05)
    assert ForceResidualTask().value(grasp, state) == pytest.approx(eps_f)
    assert MomentResidualTask(moment_scale=0.05).value(grasp, state) == pytest.approx(eps_m)
    # planar: f keeps x, y; m keeps z
    assert ForceResidualTask().compute_error(grasp, state).shape == (2,)
    assert MomentResidualTask().compute_error(grasp, state).shape == (1,)


def test_bad_task_input():
    with pytest.raises(InvalidInput, match="unknown form 'cubic'"):
        ForceResidualTask(form="cubic")
    with pytest.raises(InvalidInput, match="semi_axes"):
        PalmDistanceTask("palm_A", (0.1, -1.0, 1.0))
    with pytest.raises(InvalidInput, match="target"):
        FingertipPositionTask("tip_1", [0.0, np.nan, 0.0])
    with pytest.raises(InvalidInput, match="gain"):
        PostureTask(np.zeros(3), gain=-1.0)
