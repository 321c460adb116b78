"""The secondary tasks of eqs. 24-26 in 3-D, on Alex with its profile (coupled fingers).

Alex (``alex_psyonic_hands``) in its controller coordinates: 29 of them, the q2 of each
non-thumb finger following its q1 (``q = S q_a + o``). The tasks see ``q_a`` only; their
Jacobians are checked by central differences that move ``q_a`` with the robot's
``integrate`` (``Grasp.integrate``), on the sphere grasp of the default posture and the
spheroid hand-over placement B (ALEX.md sections 2 and 6, built as tests/model/
test_grasp_3d.py builds them).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from tests.model.test_grasp_3d import setup
from wbqp.constraints import JointLimits
from wbqp.control import Controller, TaskStack
from wbqp.errors import InvalidInput, UnknownRobot
from wbqp.model.robot import Robot
from wbqp.tasks import ManipulabilityTask, ObjectPoseTask, PalmDistanceTask, PostureTask

STEP = 1e-6
TIPS = tuple(
    f"{side}_{finger}_anchor"
    for side in ("Left", "Right")
    for finger in ("thumb", "index", "middle", "ring", "pinky")
)
PALMS = ("Left_thumb_base", "Right_thumb_base")
# the palm centroid (centre of the palm mesh's convex hull) in the palm frame, m
PALM_CENTROIDS = {
    "Left_thumb_base": (0.0229, -0.0100, -0.0229),
    "Right_thumb_base": (-0.0229, -0.0100, -0.0229),
}


@pytest.fixture(scope="module")
def alex_coupled() -> Robot:
    """Alex with its profile (coupled fingers, locked neck), kinematics only."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return Robot.load("alex_psyonic_hands", load_collision=False)
    except UnknownRobot:
        pytest.skip("example-robot-data (alex_psyonic_hands) is not installed")


@pytest.fixture(scope="module", params=["sphere", "spheroid"])
def case(request, alex_coupled):
    return setup(alex_coupled, request.param)


def central_difference(grasp, state, function):
    """d function / d q~ by central differences, ``q_a`` moved with ``Robot.integrate``."""
    columns = []
    for j in range(grasp.n):
        step = np.zeros(grasp.n)
        step[j] = STEP
        plus = np.atleast_1d(function(grasp.integrate(state, step)))
        minus = np.atleast_1d(function(grasp.integrate(state, -step)))
        columns.append((plus - minus) / (2.0 * STEP))
    return np.stack(columns, axis=-1)


# ------------------------------------------------------------------- manipulability


def test_each_finger_has_a_full_rank_three_row_jacobian(alex_coupled, case):
    grasp, state = case
    robot = grasp.robot
    for tip in TIPS:
        chain = robot.chain_indices(tip)
        # spine + arm + finger: 11 columns for a coupled finger (its q1), 12 for a thumb
        assert chain.size == (12 if "thumb" in tip else 11)
        task = ManipulabilityTask(tip, 0.0, rows=(0, 1, 2))
        w = task.value(grasp, state)
        J = robot.finger_position_jacobian(tip, (0, 1, 2), state.q)
        singular_values = np.linalg.svd(J, compute_uv=False)
        assert w == pytest.approx(math.prod(singular_values), rel=1e-10)
        # far from singular: ALEX.md's sigma_min of spine + arm + finger, 0.22-0.49 m/rad
        assert 0.05 < w < 0.5 and singular_values.min() > 0.2


def test_manipulability_gradient_matches_central_differences(case):
    """Every tip, coupled fingers and 2-DOF thumbs, through the task (batched path)."""
    grasp, state = case
    tasks = [ManipulabilityTask(tip, 0.0, rows=(0, 1, 2)) for tip in TIPS]
    for task in tasks:
        J = task.compute_jacobian(grasp, state)
        fd = -central_difference(grasp, state, lambda s, t=task: t.compute_error(grasp, s))
        scale = max(float(np.abs(fd).max()), 1e-12)
        assert np.abs(J - fd).max() <= 1e-6 * scale, task.tip
        assert np.all(J[0, grasp.robot.nv :] == 0.0)  # no contact-variable columns
        # the coupled q2 is not a coordinate: its effect is in the driver's column
        chain = set(grasp.robot.chain_indices(task.tip).tolist())
        assert np.all(J[0, [k for k in range(grasp.robot.nv) if k not in chain]] == 0.0)


def test_the_coupling_enters_the_gradient(alex_coupled, case):
    """The driver's column is the chain rule on the bare model: ``dg/dq1 + ratio dg/dq2``.

    ``g(q_model) = sqrt(det(J_a J_a^T))`` with ``J_a = J_chain(q_model) S`` (q2's column
    folded into q1's with the ratio), computed with Pinocchio on the 37-coordinate model.
    """
    grasp, state = case
    tip = "Left_index_anchor"
    task = ManipulabilityTask(tip, 0.0, rows=(0, 1, 2))
    column = task.compute_jacobian(grasp, state)[0, alex_coupled.joint_index("Left_index_q1")]
    robot = alex_coupled
    coupling = next(c for c in robot.couplings if c.driver == "Left_index_q1")
    q_model = robot.model_configuration(state.q)
    i1 = int(robot.model.joints[robot.model.getJointId("Left_index_q1")].idx_q)
    i2 = int(robot.model.joints[robot.model.getJointId("Left_index_q2")].idx_q)

    def w_model(qm):
        import pinocchio as pin

        data = robot.model.createData()
        pin.computeJointJacobians(robot.model, data, qm)
        pin.updateFramePlacements(robot.model, data)
        frame = robot.frame_id(tip)
        J = pin.getFrameJacobian(robot.model, data, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
        joint = int(robot.model.frames[frame].parentJoint)
        columns = [int(robot.model.joints[j].idx_v) for j in list(robot.model.supports[joint])[1:]]
        position = {v: k for k, v in enumerate(columns)}
        Jc = J[:, columns]
        Jc[:, position[i1]] += coupling.ratio * Jc[:, position[i2]]  # J S
        Jc = np.delete(Jc, position[i2], axis=1)
        return math.sqrt(np.linalg.det(Jc @ Jc.T))

    partials = []
    for index in (i1, i2):
        dq = np.zeros(robot.model.nq)
        dq[index] = STEP
        partials.append((w_model(q_model + dq) - w_model(q_model - dq)) / (2 * STEP))
    assert column == pytest.approx(partials[0] + coupling.ratio * partials[1], rel=1e-6)


def test_manipulability_rows_in_a_stack_raise_a_finger_above_its_threshold(alex_coupled):
    """Alex's 10 manipulability inequalities as one level under the object task.

    Two tips start below their threshold (set 3 % above their w); the level's rows push
    them back up within a few ticks while the object task closes the grasp (its error
    decays as it does alone), the others (threshold 0) stay satisfied.
    """
    grasp, state = setup(alex_coupled, "sphere")
    low = ("Left_index_anchor", "Right_thumb_anchor")
    tasks = []
    for tip in TIPS:
        w = ManipulabilityTask(tip, 0.0, rows=(0, 1, 2)).value(grasp, state)
        threshold = 1.03 * w if tip in low else 0.0
        tasks.append(ManipulabilityTask(tip, threshold, gain=10.0, rows=(0, 1, 2), margin=0.02))
    stack = TaskStack(
        [ObjectPoseTask(gain=10.0), tasks, PostureTask(state.q, gain=1.0)],
        [JointLimits(alex_coupled)],
        dt=0.01,
    )
    levels, _ = stack.build_levels(grasp, state)
    assert levels[1].A.shape == (10, grasp.n)
    controller = Controller(grasp, stack, dt=0.01)
    controller.reset(state.q, state.object_rotation, state.object_position, eta=state.eta)
    errors = [task.compute_error(grasp, state)[0] for task in tasks]
    assert all(errors[TIPS.index(t)] > 0.0 for t in low)
    object_error = np.abs(grasp.object_pose_errors(state)).max()  # 4.5 mm: rounded posture
    for _ in range(25):
        command = controller.step()
        assert command.diagnostics.status.startswith("solved")
    after = controller.state
    for task in tasks:
        assert task.compute_error(controller.grasp, after)[0] <= 0.0, task.tip
    # without the level the same loop leaves them below (w / w0 = 1.001 and 1.010)
    alone = Controller(
        grasp,
        TaskStack([ObjectPoseTask(gain=10.0), PostureTask(state.q, gain=1.0)], dt=0.01),
        dt=0.01,
    )
    alone.reset(state.q, state.object_rotation, state.object_position, eta=state.eta)
    for _ in range(25):
        alone.step()
    for tip in low:
        task = tasks[TIPS.index(tip)]
        assert task.compute_error(alone.grasp, alone.state)[0] > 0.0, tip
    # the object task (higher priority) decays as alone, e^(-10 * 0.25) = 0.08
    assert np.abs(controller.grasp.object_pose_errors(after)).max() < 0.1 * object_error


# ------------------------------------------------------------------------ palm distance


@pytest.mark.parametrize("surface_frame", ["object", "palm"])
@pytest.mark.parametrize("palm", PALMS)
def test_palm_distance_jacobian_matches_central_differences(case, palm, surface_frame):
    grasp, state = case
    semi_axes = (0.12, 0.16, 0.14) if surface_frame == "object" else (0.09, 0.06, 0.11)
    for offset in ((0.0, 0.0, 0.0), PALM_CENTROIDS[palm]):
        task = PalmDistanceTask(palm, semi_axes, offset=offset, surface_frame=surface_frame)
        J = task.compute_jacobian(grasp, state)
        fd = -central_difference(grasp, state, lambda s, t=task: t.compute_error(grasp, s))
        assert np.abs(J - fd).max() <= 1e-7 * max(float(np.abs(fd).max()), 1.0)
        assert np.abs(J).max() > 0.1  # the palm moves F (not a trivially zero check)
        assert np.all(J[0, grasp.robot.nv :] == 0.0)


def test_palm_distance_values_follow_eq_26(alex_coupled, case):
    """``F`` by hand in each frame; with a sphere ``S`` both frames give the same ``F``."""
    grasp, state = case
    robot = alex_coupled
    for palm in PALMS:
        R, p = robot.frame_pose(palm, state.q)
        offset = np.array(PALM_CENTROIDS[palm])
        centre = p + R @ offset
        axes = np.array([0.12, 0.16, 0.14])
        in_object = state.object_rotation.T @ (centre - state.object_position)
        task = PalmDistanceTask(palm, axes, offset=offset)
        assert task.value(grasp, state) == pytest.approx(
            float(np.sum((in_object / axes) ** 2) - 1.0), abs=1e-12
        )
        in_palm = R.T @ (state.object_position - centre)
        task = PalmDistanceTask(palm, axes, offset=offset, surface_frame="palm")
        assert task.value(grasp, state) == pytest.approx(
            float(np.sum((in_palm / axes) ** 2) - 1.0), abs=1e-12
        )
        sphere = (0.1, 0.1, 0.1)
        a = PalmDistanceTask(palm, sphere, offset=offset).value(grasp, state)
        b = PalmDistanceTask(palm, sphere, offset=offset, surface_frame="palm").value(grasp, state)
        assert a == pytest.approx(b, abs=1e-12)


def test_palm_distance_on_alex_grasps(case):
    """Where each palm centroid is: outside a 10 mm margin ellipsoid of the palm, inside a
    loose one; the rows push out only inside (``-K F`` lower bound)."""
    grasp, state = case
    for palm in PALMS:
        tight = PalmDistanceTask(palm, (0.05, 0.03, 0.06), offset=PALM_CENTROIDS[palm])
        assert tight.value(grasp, state) > 0.0 and not tight.is_active(grasp, state)
        loose = PalmDistanceTask(palm, (0.3, 0.3, 0.3), offset=PALM_CENTROIDS[palm])
        assert loose.is_active(grasp, state)
        rows = loose.compute_rows(grasp, state)
        assert rows.lower[0] == pytest.approx(-loose.gain * loose.value(grasp, state))
        assert rows.lower[0] > 0.0 and rows.upper[0] == np.inf


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"offset": (0.0, 0.0)}, "offset must be three finite lengths"),
        ({"offset": (0.0, np.nan, 0.0)}, "offset must be three finite lengths"),
        ({"surface_frame": "world"}, "surface_frame must be one of object, palm"),
    ],
)
def test_palm_distance_refuses_bad_arguments(kwargs, match):
    with pytest.raises(InvalidInput, match=match):
        PalmDistanceTask("Left_thumb_base", (0.1, 0.1, 0.1), **kwargs)
