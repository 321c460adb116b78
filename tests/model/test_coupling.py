"""Joint couplings q = S q_a + o: the chain rule, the driver's limits, and the errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbqp.constraints import JointLimits
from wbqp.errors import InvalidInput, UnknownJoint
from wbqp.ik import IKSolver
from wbqp.model.coupling import ActuationMap, JointCoupling
from wbqp.model.erd import installed_urdfs
from wbqp.model.robot import Robot
from wbqp.tasks import FingertipPositionTask, PostureTask

RATIO, OFFSET = 1.05851325, 0.72349796
SIDES = ("Left", "Right")
TIPS = tuple(
    f"{s}_{f}_anchor" for s in SIDES for f in ("thumb", "index", "middle", "ring", "pinky")
)
COUPLINGS = tuple(
    JointCoupling(f"{s}_{f}_q2", f"{s}_{f}_q1", RATIO, OFFSET)
    for s in SIDES
    for f in ("index", "middle", "ring", "pinky")
)


@pytest.fixture(scope="module")
def alex_model() -> pin.Model:
    return pin.buildModelFromUrdf(str(installed_urdfs()["alex_psyonic_hands"]))


@pytest.fixture(scope="module")
def coupled(alex_model: pin.Model) -> Robot:
    return Robot(alex_model, TIPS, couplings=COUPLINGS)


def _random_q(robot: Robot, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.lower_limits, robot.upper_limits)


def test_sizes_and_names(coupled: Robot) -> None:
    assert (coupled.model.nq, coupled.nq, coupled.nv) == (39, 31, 31)
    assert "Left_index_q2" not in coupled.joint_names
    assert coupled.joint_names[coupled.joint_index("Left_index_q1")] == "Left_index_q1"
    with pytest.raises(UnknownJoint, match="Left_index_q2"):
        coupled.joint_index("Left_index_q2")


def test_model_configuration_is_on_the_coupling_line(coupled: Robot) -> None:
    q = _random_q(coupled, 1)
    q_model = coupled.model_configuration(q)
    m = coupled.model
    for c in COUPLINGS:
        i_joint = int(m.joints[m.getJointId(c.joint)].idx_q)
        i_driver = int(m.joints[m.getJointId(c.driver)].idx_q)
        assert q_model[i_joint] == pytest.approx(RATIO * q_model[i_driver] + OFFSET, abs=1e-15)
    np.testing.assert_array_equal(coupled.actuation.reduce_configuration(q_model), q)


def test_selection_matrix_is_the_chain_rule(coupled: Robot) -> None:
    """J_a = J S, and S maps v_a to the model velocity."""
    rng = np.random.default_rng(2)
    J = rng.standard_normal((6, coupled.model.nv))
    np.testing.assert_allclose(
        coupled.actuated_columns(J), J @ coupled.actuation.selection, atol=1e-14
    )
    v = rng.standard_normal(coupled.nv)
    np.testing.assert_allclose(
        coupled.actuation.model_velocity(v), coupled.actuation.selection @ v, atol=1e-15
    )


@pytest.mark.parametrize("seed", [3, 4, 5])
@pytest.mark.parametrize("frame", ["Left_index_anchor", "Right_pinky_anchor", "Left_thumb_anchor"])
def test_frame_jacobian_matches_finite_differences(coupled: Robot, seed: int, frame: str) -> None:
    """Central differences over the actuated coordinates: position and orientation rows."""
    q = _random_q(coupled, seed)
    J = coupled.frame_jacobian(frame, q)
    h = 1e-6
    for k in range(coupled.nv):
        dq = np.zeros(coupled.nv)
        dq[k] = h
        R_plus, p_plus = coupled.frame_pose(frame, q + dq)
        R_minus, p_minus = coupled.frame_pose(frame, q - dq)
        np.testing.assert_allclose((p_plus - p_minus) / (2 * h), J[:3, k], atol=1e-8)
        omega = pin.log3(R_plus @ R_minus.T) / (2 * h)
        np.testing.assert_allclose(omega, J[3:, k], atol=1e-8)


def test_chain_of_a_coupled_finger_holds_its_driver_only(coupled: Robot) -> None:
    chain = coupled.chain_indices("Left_index_anchor")
    names = [coupled.joint_names[i] for i in chain]
    assert names[-1] == "Left_index_q1"
    assert "Left_index_q2" not in names
    assert len(names) == 3 + 7 + 1


def test_driver_limits_include_the_coupled_joints(coupled: Robot) -> None:
    m = coupled.model
    q2 = m.joints[m.getJointId("Left_index_q2")].idx_q
    expected_upper = (m.upperPositionLimit[q2] - OFFSET) / RATIO  # q2 hits 2.659 at q1 = 1.828
    i = coupled.joint_q_index("Left_index_q1")
    assert coupled.upper_limits[i] == pytest.approx(expected_upper, abs=1e-12)
    assert coupled.upper_limits[i] == pytest.approx(1.8281, abs=1e-4)
    assert coupled.lower_limits[i] == 0.0  # q1's own limit is the tighter one


def test_negative_ratio_swaps_the_driver_bounds(alex_model: pin.Model) -> None:
    coupling = JointCoupling("Left_index_q2", "Left_index_q1", -2.0, 2.0)
    robot = Robot(alex_model, (), couplings=[coupling])
    i = robot.joint_q_index("Left_index_q1")
    # 0 <= -2 q1 + 2 <= 2.659  ->  -0.3295 <= q1 <= 1, intersected with [0, 2.094]
    assert robot.lower_limits[i] == pytest.approx(0.0)
    assert robot.upper_limits[i] == pytest.approx(1.0)


def test_coupled_ik_reaches_its_target_and_stays_on_the_curve(coupled: Robot) -> None:
    q = coupled.neutral()
    q[coupled.joint_q_index("Left_index_q1")] = 0.5
    tip = "Left_index_anchor"
    target = coupled.frame_position(tip, q) + np.array([0.01, -0.01, 0.02])
    ik = IKSolver(
        coupled, [FingertipPositionTask(tip, target), PostureTask(q)], [JointLimits()], dt=0.01
    )
    for _ in range(300):
        q = coupled.integrate(q, ik.solve(q), 0.01)
    assert np.linalg.norm(coupled.frame_position(tip, q) - target) < 1e-6
    assert np.all(q >= coupled.lower_limits - 1e-9)
    assert np.all(q <= coupled.upper_limits + 1e-9)


@pytest.mark.parametrize(
    ("couplings", "error", "match"),
    [
        ([JointCoupling("nope", "Left_index_q1", 1.0, 0.0)], UnknownJoint, "nope"),
        ([JointCoupling("Left_index_q2", "nope", 1.0, 0.0)], UnknownJoint, "nope"),
        (
            [
                JointCoupling("Left_index_q2", "Left_index_q1", 1.0, 0.0),
                JointCoupling("Left_index_q2", "Left_middle_q1", 1.0, 0.0),
            ],
            InvalidInput,
            "coupled twice",
        ),
        (
            [
                JointCoupling("Left_index_q2", "Left_index_q1", 1.0, 0.0),
                JointCoupling("Left_index_q1", "Left_middle_q1", 1.0, 0.0),
            ],
            InvalidInput,
            "cannot drive another",
        ),
    ],
)
def test_bad_couplings_are_refused(
    alex_model: pin.Model, couplings: list[JointCoupling], error: type, match: str
) -> None:
    with pytest.raises(error, match=match):
        ActuationMap(alex_model, couplings)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"ratio": 0.0}, "ratio"),
        ({"ratio": float("nan")}, "ratio"),
        ({"offset": float("inf")}, "offset"),
        ({"driver": "a"}, "itself"),
    ],
)
def test_coupling_values_are_checked(kwargs: dict[str, object], match: str) -> None:
    values: dict[str, object] = {"joint": "a", "driver": "b", "ratio": 1.0, "offset": 0.0}
    values.update(kwargs)
    with pytest.raises(InvalidInput, match=match):
        JointCoupling(**values)  # type: ignore[arg-type]


def test_multi_dof_joint_cannot_be_coupled() -> None:
    model = pin.buildModelFromUrdf(
        str(installed_urdfs()["g1_29dof_rev_1_0"]), pin.JointModelFreeFlyer()
    )
    with pytest.raises(InvalidInput, match="1-DOF"):
        ActuationMap(model, [JointCoupling("root_joint", "left_knee_joint", 1.0, 0.0)])


@pytest.mark.parametrize("tip", ["Left_index_anchor", "Right_middle_anchor", "Left_thumb_anchor"])
@pytest.mark.parametrize("rows", [(0, 1, 2), (0, 1, 2, 3, 4, 5)])
def test_manipulability_gradient_of_a_coupled_chain(coupled: Robot, tip: str, rows) -> None:
    """dw/dq_a (chain rule through q = S q_a + o) against central differences over q_a."""
    q = _random_q(coupled, 7)
    gradient = coupled.manipulability_gradient(tip, rows, q)
    h = 1e-6
    fd = np.zeros(coupled.nv)
    for k in range(coupled.nv):
        dq = np.zeros(coupled.nv)
        dq[k] = h
        fd[k] = (
            coupled.manipulability(tip, rows, q + dq) - coupled.manipulability(tip, rows, q - dq)
        ) / (2 * h)
    assert np.linalg.norm(gradient - fd) <= 1e-6 * np.linalg.norm(gradient)
    assert np.any(gradient[coupled.chain_indices(tip)] != 0.0)


@pytest.mark.parametrize("tip", ["Left_index_anchor", "Left_thumb_anchor", "Right_thumb_anchor"])
def test_jacobian_derivative_of_a_coupled_chain(coupled: Robot, tip: str) -> None:
    """dJ_a/dq_a[:, :, k] equals the central difference of J_a along q_a[chain[k]].

    The thumbs have no coupled joint but sit after the coupled fingers in the model: their
    controller columns are not the model's (the derivative was 0.15-0.56 off before).
    """
    q = _random_q(coupled, 8)
    chain = coupled.chain_indices(tip)
    dJ = coupled.jacobian_derivative(tip, (0, 1, 2), q)
    h = 1e-6
    for k, column in enumerate(chain):
        dq = np.zeros(coupled.nv)
        dq[column] = h
        plus = coupled.finger_position_jacobian(tip, (0, 1, 2), q + dq)
        minus = coupled.finger_position_jacobian(tip, (0, 1, 2), q - dq)
        np.testing.assert_allclose(dJ[:, :, k], (plus - minus) / (2 * h), atol=1e-7)


def test_batched_manipulability_of_coupled_chains_equals_the_single_path(coupled: Robot) -> None:
    tips = ["Left_index_anchor", "Left_thumb_anchor", "Right_ring_anchor"]
    coupled.update(_random_q(coupled, 9))
    ws, gradients, valid = coupled._manipulability_batch(tips, (0, 1, 2))
    assert all(valid)
    for tip, w, gradient in zip(tips, ws, gradients):
        w1, g1 = coupled._manipulability_and_gradient(tip, (0, 1, 2))
        assert w == pytest.approx(w1, rel=1e-13)
        np.testing.assert_allclose(gradient, g1, rtol=0, atol=1e-13 * np.abs(g1).max())


@pytest.mark.parametrize("shared_driver", [False, True])
def test_compiled_chain_rule_is_the_numpy_one_bit_for_bit(
    alex_model: pin.Model, shared_driver: bool
) -> None:
    """``actuated_columns`` through the kernel gives the numpy path's floats, every layout;
    with one driver per coupled joint (Alex) and with a driver of two joints (the loop)."""
    from wbqp.model import kernels

    couplings = COUPLINGS
    if shared_driver:
        couplings = (*COUPLINGS[:1], JointCoupling("Left_middle_q2", "Left_index_q1", -0.5, 0.1))
    actuation = Robot(alex_model, (), couplings=couplings).actuation
    assert actuation._distinct_drivers is not shared_driver
    rng = np.random.default_rng(11)
    J = rng.standard_normal((6, actuation.model_nv))
    J[:, actuation._coupled_v[0]] = -0.0  # signed zeros through the products and sums
    J[2] = 0.0
    previous = kernels.set_enabled(False)
    try:
        want = [actuation.actuated_columns(x) for x in (J, np.asfortranarray(J), J[3:4])]
        kernels.set_enabled(True)
        if not kernels.ENABLED:
            pytest.skip("numba is not installed")
        got = [actuation.actuated_columns(x) for x in (J, np.asfortranarray(J), J[3:4])]
    finally:
        kernels.set_enabled(previous)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        assert g.flags["F_CONTIGUOUS"] == w.flags["F_CONTIGUOUS"]  # later products: same order
        assert g.tobytes(order="A") == w.tobytes(order="A")
    np.testing.assert_allclose(got[0], J @ actuation.selection, rtol=0, atol=1e-14)
