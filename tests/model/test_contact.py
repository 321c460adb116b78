import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wbqp.errors import InvalidInput
from wbqp.model.contact import Contact, ContactType
from wbqp.model.rotations import (
    euler_xyz,
    euler_xyz_from_matrix,
    euler_xyz_rate_matrix,
    log3,
    rot_z,
)
from wbqp.model.surfaces import Cylinder, RoundedRectangle, Sphere, Spheroid

SURFACES = {
    "rounded_rectangle": (RoundedRectangle(0.05, 0.02, 0.02, 0.04), (0.03, 0.005)),
    "sphere": (Sphere(0.1), (0.4, 0.3)),
    "spheroid": (Spheroid(0.1, 0.06), (-1.0, 0.5)),
    "cylinder": (Cylinder(0.05, 0.2), (2.0, -0.03)),
}
H = 1e-6


def random_rotation(rng):
    return Rotation.random(random_state=rng).as_matrix()


def pose_derivative(fun, h=H):
    """World twist [v; omega] of a pose-valued function of a scalar, by central differences."""
    R1, p1 = fun(h)
    R2, p2 = fun(-h)
    return np.concatenate([(p1 - p2) / (2 * h), log3(R1 @ R2.T) / (2 * h)])


def fingertip_from(contact, R_o, o_o, eta, dl):
    """Invert the closure map: the fingertip pose that realises eta against an object pose."""
    sp = contact.surface.evaluate(eta[:2])
    R_F = R_o @ sp.gauss_frame @ euler_xyz(eta[2:]).T
    o_F = o_o + R_o @ (sp.point + (contact.rest_length - dl) * sp.normal)
    return R_F, o_F


@pytest.fixture(params=sorted(SURFACES))
def case(request):
    surface, xi = SURFACES[request.param]
    rng = np.random.default_rng(7)
    eta = np.array([*xi, 0.3, -0.5, 0.8])
    return Contact("tip", surface), eta, random_rotation(rng), rng.normal(size=3) * 0.2, 3e-5


def test_eta_jacobian_matches_finite_differences(case):
    """With the fingertip still, v_o = G^-T J_eta etadot (eq. 9 with qdot = 0)."""
    contact, eta, R_F, o_F, dl = case
    ck = contact.kinematics(R_F, o_F, eta, dl)
    for j in range(5):

        def moved(s, j=j):
            e = eta.copy()
            e[j] += s
            return contact.object_pose(R_F, o_F, e, dl)

        twist = pose_derivative(moved)
        predicted = np.linalg.solve(ck.grasp_transpose, ck.eta_jacobian[:, j])
        np.testing.assert_allclose(twist, predicted, atol=1e-7 * max(1, np.abs(predicted).max()))


def test_compression_jacobian_matches_finite_differences(case):
    contact, eta, R_F, o_F, dl = case
    ck = contact.kinematics(R_F, o_F, eta, dl)
    twist = pose_derivative(lambda s: contact.object_pose(R_F, o_F, eta, dl + s))
    np.testing.assert_allclose(ck.grasp_transpose @ twist, ck.compression_jacobian, atol=1e-8)


def test_fingertip_twist_maps_through_grasp_matrix(case):
    """With eta and dl still, the fingertip twist is G_i^T v_o (eq. 9)."""
    contact, eta, R_F, o_F, dl = case
    ck = contact.kinematics(R_F, o_F, eta, dl)
    rng = np.random.default_rng(3)
    w = rng.normal(size=6)

    def moved(s):
        R = Rotation.from_rotvec(w[3:] * s).as_matrix() @ R_F
        return contact.object_pose(R, o_F + w[:3] * s, eta, dl)

    np.testing.assert_allclose(ck.grasp_transpose @ pose_derivative(moved), w, atol=1e-7)


def test_printed_blocks_of_eq_9(case):
    """J_eta = [-(J_xi + J'_xi), J_theta] with the blocks of MATH.md 1."""
    contact, eta, R_F, o_F, dl = case
    ck = contact.kinematics(R_F, o_F, eta, dl)
    sp = contact.surface.evaluate(eta[:2])
    R_o = ck.rotation_object
    J_xi = np.vstack([R_o @ sp.c_xi, R_o @ sp.frame_angular_jacobian])
    J_xi_prime = np.vstack(
        [(contact.rest_length - dl) * R_o @ sp.normal_derivative, np.zeros((3, 2))]
    )
    J_theta = np.vstack([np.zeros((3, 3)), R_F @ euler_xyz_rate_matrix(eta[2:])])
    np.testing.assert_allclose(
        ck.eta_jacobian, np.hstack([-(J_xi + J_xi_prime), J_theta]), atol=1e-12
    )
    lever = o_F - ck.position_object  # G_i^T = [[I, -S(o_F - o_o)], [0, I]]
    expected = np.eye(6)
    expected[:3, 3:] = -np.array(
        [[0, -lever[2], lever[1]], [lever[2], 0, -lever[0]], [-lever[1], lever[0], 0]]
    )
    np.testing.assert_allclose(ck.grasp_transpose, expected, atol=1e-15)


def test_closure_map_consistency(case):
    """eta from a pose: the pose through the chain is that pose; the tip is l - dl out."""
    contact, eta, _, _, dl = case
    rng = np.random.default_rng(11)
    R_o, o_o = random_rotation(rng), rng.normal(size=3)
    R_F, o_F = fingertip_from(contact, R_o, o_o, eta, dl)
    found = contact.initialize(R_F, o_F, R_o, o_o, eta_guess=eta + 0.01)
    np.testing.assert_allclose(contact.surface.difference(found[:2], eta[:2]), 0, atol=1e-10)
    R, p = contact.object_pose(R_F, o_F, found, dl)
    np.testing.assert_allclose(p, o_o, atol=1e-10)
    assert np.linalg.norm(log3(R @ R_o.T)) < 1e-10
    ck = contact.kinematics(R_F, o_F, found, dl)
    assert np.linalg.norm(o_F - ck.contact_point) == pytest.approx(
        contact.rest_length - dl, abs=1e-12
    )
    np.testing.assert_allclose(
        (o_F - ck.contact_point) / (contact.rest_length - dl), ck.contact_normal, atol=1e-9
    )
    local = R_o.T @ (ck.contact_point - o_o)
    np.testing.assert_allclose(local, contact.surface.point(found[:2]), atol=1e-12)


def test_initialize_without_guess_uses_projection():
    surface = RoundedRectangle(0.05, 0.02, 0.02, 0.04)
    contact = Contact("tip", surface, ContactType.PLANAR_SLIDING)
    eta = np.array([0.12, 0.0, math.pi / 2, 2.6, 0.0])  # theta2 beyond pi/2: planar branch
    R_o, o_o = rot_z(0.3), np.array([0.1, -0.2, 0.0])
    R_F, o_F = fingertip_from(contact, R_o, o_o, eta, 0.0)
    found = contact.initialize(R_F, o_F, R_o, o_o)
    np.testing.assert_allclose(found, eta, atol=1e-10)


def test_planar_contact_frees_u_and_theta2():
    assert ContactType.PLANAR_SLIDING.free == (0, 3)
    assert ContactType.PLANAR_FIXED.free == (3,)
    assert ContactType.FIXED.free == (2, 3, 4)
    assert ContactType.SLIDING.free == (0, 1, 2, 3, 4)


def test_euler_rate_matrix_and_determinant():
    theta = np.array([0.3, -0.7, 1.1])
    Hm = euler_xyz_rate_matrix(theta)
    assert np.linalg.det(Hm) == pytest.approx(math.cos(theta[1]))
    for j in range(3):
        step = np.zeros(3)
        step[j] = H
        R1, R2 = euler_xyz(theta + step), euler_xyz(theta - step)
        np.testing.assert_allclose(log3(R1 @ R2.T) / (2 * H), Hm[:, j], atol=1e-8)


@pytest.mark.parametrize(
    "theta", [(0.3, -0.7, 1.1), (2.0, 1.2, -2.5), (0.4, math.pi / 2, 0.2), (0.4, -math.pi / 2, 0.2)]
)
def test_euler_extraction_round_trip(theta):
    R = euler_xyz(np.array(theta))
    np.testing.assert_allclose(euler_xyz(euler_xyz_from_matrix(R, np.array(theta))), R, atol=1e-9)
    np.testing.assert_allclose(euler_xyz(euler_xyz_from_matrix(R)), R, atol=1e-9)


def test_bad_contact_input():
    surface = Sphere(0.1)
    with pytest.raises(InvalidInput, match="rest_length"):
        Contact("tip", surface, rest_length=-1.0)
    with pytest.raises(InvalidInput, match="contact_type"):
        Contact("tip", surface, contact_type="sliding")  # type: ignore[arg-type]
    contact = Contact("tip", surface)
    with pytest.raises(InvalidInput, match="eta"):
        contact.kinematics(np.eye(3), np.zeros(3), np.zeros(4), 0.0)
    with pytest.raises(InvalidInput, match="fingertip_position"):
        contact.kinematics(np.eye(3), [0.0, np.nan, 0.0], np.zeros(5), 0.0)
