"""Stage 2's arm integral and soft normal stiffness (``ForceGains.arm_integral``,
``ForceGains.normal_position``; wbqp.control.force), on the planar robot."""

from __future__ import annotations

import numpy as np
import pytest

from wbqp.control.force import ForceGains
from wbqp.control.stage2 import Stage2Controller

from .conftest import F_D, Refs

H = 2e-3


def _normals(angles: np.ndarray) -> list[list[float]]:
    return np.column_stack([np.cos(angles), np.sin(angles), np.zeros(angles.size)]).tolist()


def _state(robot, scenario, seed: int = 7):
    rng = np.random.default_rng(seed)
    q = scenario.start_q + rng.normal(scale=0.02, size=robot.nq)
    qdot = rng.normal(scale=0.1, size=robot.nv)
    return rng, q, qdot, _normals(rng.uniform(0.0, 2 * np.pi, 4))


def test_the_arm_integral_adds_its_mass_weighted_integral_and_is_clamped(robot, scenario):
    """``tau = M_aa (k_a e + d_a edot + k_ia int e) + g``: one step adds ``M_aa k_ia h e``."""
    rng, q, qdot, normals = _state(robot, scenario)
    q_ref = q + rng.normal(scale=0.01, size=robot.nq)
    refs = Refs(q_ref, qdot, np.zeros(4))
    plain = Stage2Controller(robot, ForceGains(), period=H)
    k_ia = 5e4
    integral = Stage2Controller(robot, ForceGains(arm_integral=k_ia), period=H)
    for stage2 in (plain, integral):
        stage2.command(refs)
    arm = plain.force.arm_joints
    assert arm.size > 0
    tau0 = plain.torques(0.0, q, qdot, [0.0] * 4, normals)
    tau1 = integral.torques(0.0, q, qdot, [0.0] * 4, normals)
    e = (q_ref - q)[arm]
    M = integral.force.mass_matrix()[np.ix_(arm, arm)]
    np.testing.assert_allclose(tau1[arm] - tau0[arm], M @ (k_ia * H * e), rtol=1e-9, atol=1e-12)
    finger = np.setdiff1d(np.arange(robot.nv), arm)
    np.testing.assert_array_equal(tau1[finger], tau0[finger])
    # anti-windup: |k_ia int e| <= arm_integral_limit * k_a on every arm joint
    gains = integral.gains
    for _ in range(2000):
        integral.torques(0.0, q, qdot, [0.0] * 4, normals)
    bound = gains.arm_integral_limit * gains.arm_stiffness / k_ia
    assert np.abs(integral.force._arm_integral).max() == pytest.approx(bound)
    integral.reset(q)
    assert not integral.force._arm_integral.any()


@pytest.mark.parametrize("ratio", [0.0, 0.3])
def test_a_pushing_tips_normal_stiffness_is_the_fraction_and_its_derivative_exact(
    robot, scenario, ratio
):
    """``k_P (I - (1 - r) n n^T) dp`` on a tip with ``f_d > 0``, and the law's ``dtau/dq``
    against central differences. The sensed forces are chosen so that each pushing tip's
    normal force term vanishes (``f_d + k_F (f_d - f_m) = 0``, no integral gain): what the
    derivatives leave out (the turning Jacobians times that force) is then zero."""
    rng, q, qdot, normals = _state(robot, scenario, seed=11)
    q_ref = q + rng.normal(scale=0.01, size=robot.nq)
    demand = np.array([F_D, 0.0, F_D, 1.0])
    k_f = 0.5
    sensed = np.where(demand > 0.0, demand * (1.0 + k_f) / k_f, 0.0)
    refs = Refs(q_ref, qdot, demand)
    soft = Stage2Controller(
        robot, ForceGains(integral=0.0, force=k_f, normal_position=ratio), period=H
    )
    stiff = Stage2Controller(robot, ForceGains(integral=0.0, force=k_f), period=H)
    taus = []
    for stage2 in (soft, stiff):
        stage2.command(refs)
        taus.append(stage2.torques(0.0, q, qdot, sensed.tolist(), normals))
    # the difference: + k_P (1 - r) J_i^T n_i (n_i . dp_i) on each pushing tip's finger
    tips = stiff.force.kinematics(q, qdot)
    dp = stiff.force.reference_positions(q_ref) - tips.positions
    k_p = stiff.gains.position
    expected = np.zeros(robot.nv)
    for k in np.flatnonzero(demand > 0.0):
        n = np.array(normals[k])
        u = tips.jacobians[k, :3, :].T @ n * stiff.force._finger_mask[k]
        expected -= k_p * (1.0 - ratio) * (n @ dp[k]) * u
    np.testing.assert_allclose(taus[0] - taus[1], expected, atol=1e-12)
    assert np.abs(expected).max() > 1e-3  # the test sees the term
    # dtau/dq of the soft law at its references (no position error: the turning Jacobians
    # times k_P dp vanish too), normals fixed as the derivatives take them
    at_ref = Refs(q, qdot, demand)
    soft.command(at_ref)
    soft.torques(0.0, q, qdot, sensed.tolist(), normals)
    dq = soft.derivatives()[0]
    eps = 1e-7
    dq_fd = np.zeros_like(dq)
    for j in range(robot.nv):
        e = np.zeros(robot.nv)
        e[j] = eps
        plus = soft.torques(0.0, q + e, qdot, sensed.tolist(), normals)
        minus = soft.torques(0.0, q - e, qdot, sensed.tolist(), normals)
        dq_fd[:, j] = (plus - minus) / (2 * eps)
    assert np.abs(dq - dq_fd).max() < 1e-5 * np.abs(dq_fd).max()
    stiff.command(at_ref)
    stiff.torques(0.0, q, qdot, sensed.tolist(), normals)
    assert np.abs(dq - stiff.derivatives()[0]).max() > 1.0  # the soft normal is seen
