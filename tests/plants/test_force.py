"""Stage 2 (eq. 13) without a simulator: the torque law term by term."""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.control.force import ForceGains, ParallelForceController, internal_force_error
from wbqp.errors import InvalidInput

from .conftest import F_D

TIP_1_FINGER = [3, 4]


def test_finger_and_arm_joints(robot):
    ctrl = ParallelForceController(robot)
    assert [c.tolist() for c in ctrl.finger_joints] == [[3, 4], [5, 6], [10, 11], [12, 13]]
    assert ctrl.arm_joints.tolist() == [0, 1, 2, 7, 8, 9]


def test_eq13_at_the_reference_with_the_desired_force(robot, one_finger):
    _, q = one_finger
    gains = ForceGains(arm_force_feedforward=False)
    ctrl = ParallelForceController(robot, gains)
    n = np.zeros((4, 3))
    n[0] = [0.0, 1.0, 0.0]
    f_d = np.array([F_D, 0.0, 0.0, 0.0])
    tau = ctrl.torques(q, np.zeros(14), q, np.zeros(14), f_d, f_d, n, 0.002)
    J = robot.frame_jacobian("tip_1", q)[:3]
    expected = np.zeros(14)
    expected[TIP_1_FINGER] = J[:, TIP_1_FINGER].T @ (-F_D * n[0])  # f_di only
    assert np.allclose(tau, expected, atol=1e-12)
    assert np.allclose(ctrl.integral, 0.0)


def test_eq13_force_error_terms_integral_and_damping(robot, one_finger):
    _, q = one_finger
    g = ForceGains(
        force=0.5, integral=40.0, damping=0.02, arm_force_feedforward=True,
        internal_integral=False,  # eq. 13 as printed: each tip integrates its own error
    )  # fmt: skip
    ctrl = ParallelForceController(robot, g)
    n = np.tile([0.0, 1.0, 0.0], (4, 1))
    f_d, f_m = np.array([F_D, 0.0, 0.0, 0.0]), np.array([1.5, 0.0, 0.0, 0.0])
    qdot = np.zeros(14)
    qdot[TIP_1_FINGER] = [0.1, -0.2]
    qdot_ref = np.zeros(14)
    qdot_ref[TIP_1_FINGER] = [0.05, 0.0]
    dt = 0.002
    ctrl.torques(q, qdot, q, qdot_ref, f_d, f_m, n, dt)
    tau = ctrl.torques(q, qdot, q, qdot_ref, f_d, f_m, n, dt)
    assert np.allclose(ctrl.integral, [2 * 0.5 * dt, 0.0, 0.0, 0.0])
    push = F_D + 0.5 * 0.5 + 40.0 * 2 * 0.5 * dt
    J = robot.frame_jacobian("tip_1", q)[:3]
    damping = 0.02 * (qdot - qdot_ref)[TIP_1_FINGER]  # on the velocity error
    finger = J[:, TIP_1_FINGER].T @ (-push * n[0]) - damping
    assert np.allclose(tau[TIP_1_FINGER], finger, atol=1e-12)
    arm = [0, 1, 2]  # the feedforward of the force terms on gripper A's arm
    assert np.allclose(tau[arm], J[:, arm].T @ (-push * n[0]), atol=1e-12)
    # no force demand: integral reset, position control only
    ctrl.torques(q, qdot, q, qdot, np.zeros(4), f_m, n, dt)
    assert np.allclose(ctrl.integral, 0.0)


def test_position_error_and_arm_motion_control(robot, one_finger):
    _, q_ref = one_finger
    g = ForceGains(position=200.0, damping=0.0, arm_stiffness=100.0, arm_damping=0.0)
    ctrl = ParallelForceController(robot, g)
    q = q_ref.copy()
    q[4] += 0.01
    q[0] -= 0.02
    tau = ctrl.torques(q, np.zeros(14), q_ref, np.zeros(14), np.zeros(4), np.zeros(4),
                       np.zeros((4, 3)), 0.002)  # fmt: skip
    dp = robot.frame_position("tip_1", q_ref) - robot.frame_position("tip_1", q)
    J = robot.frame_jacobian("tip_1", q)[:3, TIP_1_FINGER]
    assert np.allclose(tau[TIP_1_FINGER], J.T @ (200.0 * dp), atol=1e-12)
    import pinocchio as pin

    data = robot.model.createData()
    M = pin.crba(robot.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    arm = [0, 1, 2, 7, 8, 9]
    e = (q_ref - q)[arm]
    assert np.allclose(tau[arm], M[np.ix_(arm, arm)] @ (100.0 * e), atol=1e-12)


def test_gains_from_mapping():
    assert ForceGains.from_mapping(None) == ForceGains()
    assert ForceGains.from_mapping({"integral": 10.0}).integral == 10.0
    with pytest.raises(InvalidInput, match="unknown stage-2 gain"):
        ForceGains.from_mapping({"k_z": 1.0})
    with pytest.raises(InvalidInput):
        ForceGains(position=-1.0)


def _wrench_map(positions, normals, scale=0.05):
    return np.vstack([normals.T, np.cross(positions, normals).T / scale])


def test_internal_force_error_of_antipodal_tips_is_the_squeeze():
    p = np.array([[0.0, 0.04, 0.0], [0.0, -0.04, 0.0], [0.07, 0.0, 0.0], [0.0, 0.0, 0.0]])
    n = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    error = np.array([-0.09, 0.01, 0.3, 0.05])
    out = internal_force_error(error, p, n, np.array([True, True, False, False]))
    assert np.allclose(out, [-0.04, -0.04, 0.3, 0.05], atol=1e-15)  # others unchanged
    # a third tip that nothing balances: the squeeze of tips 1, 2 stays, its error goes
    three = internal_force_error(error, p, n, np.array([True, True, True, False]))
    assert np.allclose(three, [-0.04, -0.04, 0.0, 0.05], atol=1e-15)
    assert np.array_equal(internal_force_error(error, p, n, np.zeros(4, bool)), error)


def test_internal_force_error_is_the_null_space_projection():
    rng = np.random.default_rng(3)
    p = rng.normal(scale=0.05, size=(4, 3))
    n = rng.normal(size=(4, 3))
    n[:, 2] = 0.0  # planar: 3 independent wrench rows, one internal force
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p[:, 2] = 0.0
    error = rng.normal(size=4)
    out = internal_force_error(error, p, n, np.ones(4, bool))
    G = _wrench_map(p, n)
    assert np.allclose(G @ out, 0.0, atol=1e-12)  # loads no net wrench
    assert abs(out @ (error - out)) < 1e-12  # orthogonal projection
    assert np.linalg.norm(out) > 1e-3  # and not trivially zero


def test_internal_integral_leaves_the_net_wrench_to_the_object(robot, one_finger):
    _, q = one_finger
    ctrl = ParallelForceController(robot, ForceGains())  # internal_integral by default
    n = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    f_d, f_m = np.array([F_D, F_D, 0.0, 0.0]), np.array([F_D + 0.09, F_D - 0.01, 0.0, 0.0])
    for _ in range(10):
        ctrl.torques(q, np.zeros(14), q, np.zeros(14), f_d, f_m, n, 0.002)
    tips = ctrl.kinematics(q, np.zeros(14)).positions
    expected = internal_force_error(f_d - f_m, tips, n, f_m > 0)
    assert np.allclose(ctrl.integral, 10 * 0.002 * expected, atol=1e-15)
    assert not np.allclose(expected[:2], f_d[:2] - f_m[:2])
