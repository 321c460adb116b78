"""wbqp.model.robot: names, kinematics, Jacobians, manipulability (eq. 24) and its gradient."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from wbqp.errors import InvalidInput, ModelFileError, UnknownFrame, UnknownJoint, UnknownRobot
from wbqp.model.erd import urdf_path
from wbqp.model.robot import Robot

JOINTS_PER_GRIPPER = ("arm_1", "arm_2", "arm_3", "finger1_1", "finger1_2", "finger2_1", "finger2_2")
TIPS = ("tip_1", "tip_2", "tip_3", "tip_4")
PLANAR_ROWS = (0, 1)  # x, y of the positional Jacobian (the case study's 2 x 5 J_i)
W_BAR = 0.0255  # m^2, CASE_STUDY.md manipulability threshold

FD_STEP = 1e-6


def _random_q(robot: Robot, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.8 * robot.lower_limits, 0.8 * robot.upper_limits)


def _central_difference(robot: Robot, q: np.ndarray, fun, step: float = FD_STEP) -> np.ndarray:
    """Columns d fun / d v_k by central differences, perturbing with pin.integrate."""
    columns = []
    for k in range(robot.nv):
        dv = np.zeros(robot.nv)
        dv[k] = step
        plus = np.array(fun(robot.integrate(q, dv)), dtype=float)
        minus = np.array(fun(robot.integrate(q, -dv)), dtype=float)
        columns.append((plus - minus) / (2.0 * step))
    robot.update(q)
    return np.stack(columns, axis=-1)


def _frame_jacobian_fd(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    J = np.zeros((6, robot.nv))
    for k in range(robot.nv):
        dv = np.zeros(robot.nv)
        dv[k] = FD_STEP
        R_plus, p_plus = robot.frame_pose(frame, robot.integrate(q, dv))
        R_minus, p_minus = robot.frame_pose(frame, robot.integrate(q, -dv))
        J[:3, k] = (p_plus - p_minus) / (2 * FD_STEP)
        J[3:, k] = pin.log3(R_plus @ R_minus.T) / (2 * FD_STEP)  # world angular velocity
    robot.update(q)
    return J


# ------------------------------------------------------------------------------ names, load


def test_joint_order(planar_robot):
    expected = [f"{g}_{j}" for g in ("A", "B") for j in JOINTS_PER_GRIPPER]
    assert planar_robot.nq == planar_robot.nv == 14
    assert planar_robot.joint_names == expected
    assert [planar_robot.joint_index(n) for n in expected] == list(range(14))


def test_frames_and_limits(planar_robot):
    assert planar_robot.fingertips == TIPS
    assert planar_robot.palms == ("palm_A", "palm_B")
    for name in (*TIPS, "palm_A", "palm_B"):
        assert planar_robot.model.frames[planar_robot.frame_id(name)].name == name
    np.testing.assert_allclose(planar_robot.lower_limits, -2.618)
    np.testing.assert_allclose(planar_robot.upper_limits, 2.618)
    np.testing.assert_allclose(planar_robot.velocity_limits, 3.0)
    assert planar_robot.collision_model is not None
    assert planar_robot.collision_model.ngeoms == 18


def test_chains_and_palms(planar_robot):
    chain_a1 = [0, 1, 2, 3, 4]
    assert planar_robot.chain_indices("tip_1").tolist() == chain_a1
    assert planar_robot.chain_indices("tip_2").tolist() == [0, 1, 2, 5, 6]
    assert planar_robot.chain_indices("tip_3").tolist() == [7, 8, 9, 10, 11]
    assert planar_robot.chain_indices("tip_4").tolist() == [7, 8, 9, 12, 13]
    assert planar_robot.chain_indices("palm_B").tolist() == [7, 8, 9]
    assert [planar_robot.palm_of(t) for t in TIPS] == ["palm_A", "palm_A", "palm_B", "palm_B"]
    assert planar_robot.palm_of("A_arm_link_2") is None
    assert planar_robot.palm_of("palm_A") == "palm_A"


def test_tip_positions_case_study(planar_robot, q_start):
    planar_robot.update(q_start)
    tips = {t: planar_robot.frame_position(t) for t in TIPS}
    print({t: np.round(p, 4).tolist() for t, p in tips.items()})
    np.testing.assert_allclose(tips["tip_1"], [-0.035, 0.045, 0.0], atol=2e-3)
    np.testing.assert_allclose(tips["tip_2"], [-0.035, -0.045, 0.0], atol=2e-3)
    np.testing.assert_allclose(tips["tip_3"], [0.0677, 0.0377, 0.0], atol=2e-3)
    # tip 3 is 5 mm outside the upper-right corner arc (centre (0.05, 0.02), radius 0.02)
    distance = np.linalg.norm(tips["tip_3"][:2] - [0.05, 0.02]) - 0.02
    assert distance == pytest.approx(0.005, abs=1e-3)


def test_frame_pose_returns_copies(planar_robot, q_start):
    R, p = planar_robot.frame_pose("tip_1", q_start)
    assert R.shape == (3, 3) and p.shape == (3,)
    p[:] = 1e3
    R[:] = 0.0
    R2, p2 = planar_robot.frame_pose("tip_1")
    assert np.all(p2 != 1e3)
    np.testing.assert_allclose(R2 @ R2.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(planar_robot.frame_position("tip_1"), p2)


def test_unknown_frame_lists_known(planar_robot):
    with pytest.raises(UnknownFrame, match="tip_5") as info:
        planar_robot.frame_id("tip_5")
    assert "tip_4" in str(info.value) and "palm_A" in str(info.value)
    with pytest.raises(UnknownFrame):
        planar_robot.frame_position("nope")
    with pytest.raises(UnknownFrame, match="bad_tip"):
        Robot(planar_robot.model, fingertips=["bad_tip"])


def test_unknown_joint_lists_known(planar_robot):
    with pytest.raises(UnknownJoint, match="A_arm_9") as info:
        planar_robot.joint_index("A_arm_9")
    assert "A_arm_1" in str(info.value) and "B_finger2_2" in str(info.value)
    with pytest.raises(UnknownJoint):
        planar_robot.joint_index("A_base_joint")  # fixed joints are not in q


def test_missing_urdf_names_path(tmp_path):
    missing = tmp_path / "nowhere" / "robot.urdf"
    with pytest.raises(ModelFileError, match=re.escape(str(missing))):
        Robot.from_urdf(missing, fingertips=["tip"])


def test_unparsable_urdf_names_path(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link", encoding="utf-8")
    with pytest.raises(ModelFileError, match=re.escape(str(bad))):
        Robot.from_urdf(bad, fingertips=["tip"])


def test_unknown_robot_lists_bundled():
    with pytest.raises(UnknownRobot, match="planar_bimanual"):
        Robot.load("no_such_robot_xyz")


def test_invalid_q(planar_robot):
    with pytest.raises(InvalidInput, match="q must have length 14, got 13"):
        planar_robot.update(np.zeros(13))
    with pytest.raises(InvalidInput, match="q must be a 1-D"):
        planar_robot.update(np.zeros((14, 1)))
    q = np.zeros(14)
    q[5] = np.nan
    with pytest.raises(InvalidInput, match="q has a non-finite entry at index 5: nan"):
        planar_robot.update(q)
    with pytest.raises(InvalidInput, match="rows"):
        planar_robot.finger_position_jacobian("tip_1", rows=(0, 6))


def test_update_skips_unchanged_q(planar_robot, q_start, monkeypatch):
    calls = []
    original = pin.computeJointJacobians

    def counting(*args):
        calls.append(1)
        return original(*args)

    monkeypatch.setattr(pin, "computeJointJacobians", counting)
    planar_robot.update(q_start)
    first = len(calls)  # 0 if the robot was already at q_start, else 1
    planar_robot.update(q_start.copy())
    planar_robot.manipulability("tip_1", PLANAR_ROWS, q=q_start)
    assert len(calls) == first <= 1
    moved = q_start.copy()
    planar_robot.update(moved)
    moved[0] += 0.1  # an in-place change of the caller's array must be noticed
    planar_robot.update(moved)
    assert len(calls) == first + 1
    before = planar_robot.frame_position("tip_1")
    planar_robot.update(q_start)
    assert not np.allclose(before, planar_robot.frame_position("tip_1"))
    np.testing.assert_array_equal(planar_robot.q, q_start)


def test_summary(planar_robot):
    text = planar_robot.summary()
    for needle in ("nq = 14", "A_arm_1", "B_finger2_2", "-2.618", "tip_3", "palm_B"):
        assert needle in text
    print(text)


# ------------------------------------------------------------------------------- Jacobians


@pytest.mark.parametrize("frame", [*TIPS, "palm_A", "B_finger1_link_1"])
def test_frame_jacobian_matches_finite_differences(planar_robot, frame):
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = _random_q(planar_robot, rng)
        J = planar_robot.frame_jacobian(frame, q)
        assert J.shape == (6, planar_robot.nv)
        J_fd = _frame_jacobian_fd(planar_robot, q, frame)
        np.testing.assert_allclose(J[:3], J_fd[:3], atol=1e-8)  # linear
        np.testing.assert_allclose(J[3:], J_fd[3:], atol=1e-8)  # angular
        # planar robot: no z velocity, no roll/pitch
        np.testing.assert_allclose(J[[2, 3, 4]], 0.0, atol=1e-12)


@pytest.mark.parametrize("tip", TIPS)
def test_finger_position_jacobian(planar_robot, tip):
    rng = np.random.default_rng(5)
    q = _random_q(planar_robot, rng)
    chain = planar_robot.chain_indices(tip)
    J_full = planar_robot.frame_jacobian(tip, q)
    J_i = planar_robot.finger_position_jacobian(tip, PLANAR_ROWS)
    assert J_i.shape == (2, 5)
    np.testing.assert_array_equal(J_i, J_full[:2][:, chain])
    off_chain = np.setdiff1d(np.arange(planar_robot.nv), chain)
    np.testing.assert_array_equal(J_full[:, off_chain], 0.0)
    J_fd = _central_difference(planar_robot, q, lambda x: planar_robot.frame_position(tip, x))
    np.testing.assert_allclose(J_i, J_fd[:2][:, chain], atol=1e-8)


# --------------------------------------------------------------- manipulability (eq. 24)


def test_manipulability_at_start(planar_robot, q_start):
    values = {t: planar_robot.manipulability(t, PLANAR_ROWS, q_start) for t in TIPS}
    print({t: (round(w, 5), round(w / W_BAR, 2)) for t, w in values.items()})
    assert values["tip_1"] > 0.0
    assert all(w > W_BAR for w in values.values())
    J = planar_robot.finger_position_jacobian("tip_1", PLANAR_ROWS)
    assert values["tip_1"] == pytest.approx(np.prod(np.linalg.svd(J, compute_uv=False)))


@pytest.mark.parametrize("rows", [PLANAR_ROWS, (0, 1, 5)])
@pytest.mark.parametrize("tip", TIPS)
def test_manipulability_gradient_matches_finite_differences(planar_robot, tip, rows):
    rng = np.random.default_rng(2024)
    for _ in range(4):
        q = _random_q(planar_robot, rng)
        gradient = planar_robot.manipulability_gradient(tip, rows, q)
        fd = _central_difference(
            planar_robot, q, lambda x: planar_robot.manipulability(tip, rows, x)
        )
        assert np.linalg.norm(gradient - fd) <= 1e-6 * np.linalg.norm(gradient)
        off_chain = np.setdiff1d(np.arange(planar_robot.nv), planar_robot.chain_indices(tip))
        np.testing.assert_array_equal(gradient[off_chain], 0.0)


def test_jacobian_derivative_matches_finite_differences(planar_robot):
    rng = np.random.default_rng(7)
    q = _random_q(planar_robot, rng)
    rows = (0, 1, 5)
    chain = planar_robot.chain_indices("tip_2")
    dJ = planar_robot.jacobian_derivative("tip_2", rows, q)
    fd = _central_difference(
        planar_robot, q, lambda x: planar_robot.finger_position_jacobian("tip_2", rows, x)
    )[:, :, chain]
    np.testing.assert_allclose(dJ, fd, atol=1e-7)


def test_manipulability_gradient_at_start(planar_robot, q_start):
    gradient = planar_robot.manipulability_gradient("tip_1", PLANAR_ROWS, q_start)
    assert np.all(np.isfinite(gradient)) and np.any(gradient != 0.0)


def test_manipulability_gradient_singular_raises(planar_robot):
    q = np.zeros(planar_robot.nq)  # stretched out: the 2 x 5 Jacobian has rank 1
    assert planar_robot.manipulability("tip_1", PLANAR_ROWS, q) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(InvalidInput, match="singular"):
        planar_robot.manipulability_gradient("tip_1", PLANAR_ROWS, q)
    with pytest.raises(InvalidInput, match="singular"):  # planar robot: z row is zero
        planar_robot.manipulability_gradient("tip_1", (0, 1, 2), np.full(planar_robot.nq, 0.3))


# --------------------------------------------------------------- a 3-D robot (Panda, ERD)


PANDA_TIPS, PANDA_PALMS = ("panda_leftfinger", "panda_rightfinger"), ("panda_hand",)


@pytest.fixture(scope="module")
def panda() -> Robot:
    """example-robot-data's Panda with its mimic tag ignored: 9 independent joints."""
    return Robot.from_urdf(
        urdf_path("panda"), PANDA_TIPS, PANDA_PALMS, load_collision=False, use_mimic=False
    )


def test_panda_structure(panda):
    assert panda.nq == 9
    assert panda.palm_of("panda_leftfinger") == "panda_hand"
    assert panda.chain_indices("panda_rightfinger").tolist() == [0, 1, 2, 3, 4, 5, 6, 8]


def test_panda_mimic_tag_couples_the_fingers():
    """The URDF's mimic tag becomes a coupling: the right finger follows the left one."""
    coupled = Robot.load("panda", fingertips=PANDA_TIPS, palms=PANDA_PALMS, load_collision=False)
    assert coupled.nq == 8
    assert [c.joint for c in coupled.couplings] == ["panda_finger_joint2"]
    assert coupled.chain_indices("panda_rightfinger").tolist() == [0, 1, 2, 3, 4, 5, 6, 7]
    rng = np.random.default_rng(5)
    q = _random_q(coupled, rng)
    np.testing.assert_allclose(
        coupled.frame_jacobian("panda_rightfinger", q),
        _frame_jacobian_fd(coupled, q, "panda_rightfinger"),
        atol=1e-8,
    )


@pytest.mark.parametrize("frame", ["panda_leftfinger", "panda_hand"])
def test_panda_frame_jacobian_matches_finite_differences(panda, frame):
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = _random_q(panda, rng)
        J = panda.frame_jacobian(frame, q)
        np.testing.assert_allclose(J, _frame_jacobian_fd(panda, q, frame), atol=1e-8)


@pytest.mark.parametrize("rows", [(0, 1, 2), (0, 1, 2, 3, 4, 5), (3, 4, 5)])
def test_panda_manipulability_gradient(panda, rows):
    rng = np.random.default_rng(99)
    for _ in range(3):
        q = _random_q(panda, rng)
        gradient = panda.manipulability_gradient("panda_rightfinger", rows, q)
        fd = _central_difference(
            panda, q, lambda x: panda.manipulability("panda_rightfinger", rows, x)
        )
        assert np.linalg.norm(gradient - fd) <= 1e-6 * np.linalg.norm(gradient)


@pytest.mark.parametrize("rows", [PLANAR_ROWS, (0, 1, 5), (0, 1, 2, 3, 4, 5)])
def test_gradient_equals_tensor_contraction(panda, planar_robot, rows):
    """The O(n) contraction in manipulability_gradient equals w tr(A^-1 dJ_k J^T)."""
    rng = np.random.default_rng(3)
    for robot, tip in ((planar_robot, "tip_4"), (panda, "panda_leftfinger")):
        if robot is planar_robot and len(rows) == 6:
            continue  # the planar chain is rank 3 at most
        q = _random_q(robot, rng)
        J = robot.finger_position_jacobian(tip, rows, q)
        dJ = robot.jacobian_derivative(tip, rows)
        w = robot.manipulability(tip, rows)
        A_inv = np.linalg.inv(J @ J.T)
        expected = [w * np.trace(A_inv @ dJ[:, :, k] @ J.T) for k in range(J.shape[1])]
        gradient = robot.manipulability_gradient(tip, rows)
        np.testing.assert_allclose(
            gradient[robot.chain_indices(tip)], expected, rtol=1e-10, atol=1e-14
        )
