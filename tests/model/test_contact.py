import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wbqp.errors import InvalidInput
from wbqp.model.contact import REBASE_THRESHOLD, Contact, ContactType
from wbqp.model.rotations import (
    euler_xyz,
    euler_xyz_from_matrix,
    euler_xyz_rate_matrix,
    exp3,
    log3,
    rot_z,
)
from wbqp.model.surfaces import Cylinder, RoundedBox, RoundedRectangle, Sphere, Spheroid

BOX = RoundedBox(0.03, 0.05, 0.04, 0.02)
SURFACES = {
    "rounded_rectangle": (RoundedRectangle(0.05, 0.02, 0.02, 0.04), (0.03, 0.005)),
    "sphere": (Sphere(0.1), (0.4, 0.3)),
    "spheroid": (Spheroid(0.1, 0.06), (-1.0, 0.5)),
    "cylinder": (Cylinder(0.05, 0.2), (2.0, -0.03)),
    "rounded_box_corner": (BOX, (0.065, -0.055)),
    "rounded_box_edge": (BOX.with_axis("x"), (0.1, -0.04)),
}
SPATIAL_SURFACES = sorted(k for k in SURFACES if k != "rounded_rectangle")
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


# -- re-basing the Euler angles -------------------------------------------------------------


def theta_columns_predicted(old, eta_old, new, eta_new, R_F):
    """J_theta' = J_theta (R_base H(theta))^-1 R_base' H(theta'): the same angular velocities."""
    left = old.base_rotation @ euler_xyz_rate_matrix(eta_old[2:])
    right = new.base_rotation @ euler_xyz_rate_matrix(eta_new[2:])
    return np.linalg.solve(left, right)


@pytest.fixture(params=SPATIAL_SURFACES)
def near_singular(request):
    """A sliding contact at |cos(theta2)| = 0.45 < 0.5, with a random fingertip pose."""
    surface, xi = SURFACES[request.param]
    rng = np.random.default_rng(17)
    eta = np.array([*xi, 0.7, math.acos(0.45), -1.3])
    return Contact("tip", surface), eta, random_rotation(rng), rng.normal(size=3) * 0.2, 4e-5


def test_rebase_rule():
    contact = Contact("tip", Sphere(0.1))
    eta = np.array([0.1, 0.2, 0.3, 1.0, 0.2])  # cos(1.0) = 0.54: not yet
    assert not contact.needs_rebase(eta)
    assert contact.needs_rebase(eta, threshold=0.6)
    eta[3] = math.pi - 1.1  # the other Euler branch counts too: |cos| = 0.45
    assert contact.needs_rebase(eta)
    assert REBASE_THRESHOLD == 0.5
    for kind in (ContactType.PLANAR_SLIDING, ContactType.PLANAR_FIXED):
        planar = Contact("tip", RoundedRectangle(0.05, 0.02, 0.02, 0.04), kind)
        assert not planar.needs_rebase([0.1, 0.0, math.pi / 2, math.pi / 2, 0.0])
        with pytest.raises(InvalidInput, match="never re-based"):
            planar.rebased([0.1, 0.0, math.pi / 2, math.pi / 2, 0.0])
    assert Contact("tip", Sphere(0.1), ContactType.FIXED).needs_rebase(eta)
    with pytest.raises(InvalidInput, match="threshold"):
        contact.needs_rebase(eta, threshold=1.5)


def test_rebased_contact_keeps_the_closure_map_and_jacobians(near_singular):
    """Same R_o, o_o, G^T, xi columns and J_dl; theta columns re-expressed (module docstring)."""
    contact, eta, R_F, o_F, dl = near_singular
    assert contact.needs_rebase(eta)
    new, eta_new = contact.rebased(eta)
    np.testing.assert_array_equal(eta_new, [*eta[:2], 0.0, 0.0, 0.0])
    assert not new.needs_rebase(eta_new)
    np.testing.assert_allclose(new.base_rotation, euler_xyz(eta[2:]), atol=1e-15)
    before, after = contact.kinematics(R_F, o_F, eta, dl), new.kinematics(R_F, o_F, eta_new, dl)
    for name in ("rotation_object", "position_object", "contact_point", "contact_normal"):
        np.testing.assert_allclose(getattr(after, name), getattr(before, name), atol=1e-15)
    np.testing.assert_allclose(after.grasp_transpose, before.grasp_transpose, atol=1e-15)
    np.testing.assert_allclose(after.compression_jacobian, before.compression_jacobian, atol=1e-15)
    np.testing.assert_allclose(after.eta_jacobian[:, :2], before.eta_jacobian[:, :2], atol=1e-15)
    T = theta_columns_predicted(contact, eta, new, eta_new, R_F)
    np.testing.assert_allclose(
        after.eta_jacobian[:, 2:], before.eta_jacobian[:, 2:] @ T, atol=1e-14
    )
    # a second re-basing composes: R_base'' = R_base' R(theta')
    moved = eta_new + np.array([0.0, 0.0, 0.2, -1.2, 0.4])
    twice, eta_twice = new.rebased(moved)
    np.testing.assert_allclose(
        twice.base_rotation, new.base_rotation @ euler_xyz(moved[2:]), atol=1e-15
    )
    np.testing.assert_allclose(
        twice.object_pose(R_F, o_F, eta_twice, dl)[0],
        new.object_pose(R_F, o_F, moved, dl)[0],
        atol=1e-15,
    )


def test_eta_jacobian_of_a_rebased_contact_matches_finite_differences(near_singular):
    """Eq. 9 with qdot = 0 after the re-basing, and with a random base (all surfaces)."""
    contact, eta, R_F, o_F, dl = near_singular
    rng = np.random.default_rng(23)
    rebased = contact.rebased(eta)
    other = (contact.with_theta_base(random_rotation(rng)), eta + np.array([0, 0, 0.1, -0.9, 0.3]))
    for c, e in (rebased, other):
        ck = c.kinematics(R_F, o_F, e, dl)
        for j in range(5):

            def moved(s, j=j, c=c, e=e):
                shifted = e.copy()
                shifted[j] += s
                return c.object_pose(R_F, o_F, shifted, dl)

            predicted = np.linalg.solve(ck.grasp_transpose, ck.eta_jacobian[:, j])
            np.testing.assert_allclose(
                pose_derivative(moved), predicted, atol=1e-7 * max(1, np.abs(predicted).max())
            )


def test_finite_differences_across_a_rebasing(near_singular):
    """A rotation of the contact frame that crosses the threshold mid-step.

    The contact frame turns at a constant rate ``w`` (pad frame) about the state where the
    contact is re-based: the pose at ``-h`` comes from the old angles, the one at ``+h`` from
    the new; their central difference is the object twist both sides' Jacobians predict.
    """
    contact, eta, R_F, o_F, dl = near_singular
    new, eta_new = contact.rebased(eta)
    R_cf = contact.base_rotation @ euler_xyz(eta[2:])
    w = np.random.default_rng(29).normal(size=3)

    def eta_at(c, e, s):
        """eta of contact c at R_cf exp(S(w) s) (the Euler branch nearest e)."""
        target = c.base_rotation.T @ R_cf @ exp3(w * s)
        return np.array([*e[:2], *euler_xyz_from_matrix(target, e[2:])])

    h = 1e-6
    R_plus, p_plus = new.object_pose(R_F, o_F, eta_at(new, eta_new, h), dl)
    R_minus, p_minus = contact.object_pose(R_F, o_F, eta_at(contact, eta, -h), dl)
    fd = np.concatenate([(p_plus - p_minus) / (2 * h), log3(R_plus @ R_minus.T) / (2 * h)])
    for c, e in ((contact, eta), (new, eta_new)):
        ck = c.kinematics(R_F, o_F, e, dl)
        rates = np.linalg.solve(c.base_rotation @ euler_xyz_rate_matrix(e[2:]), R_cf @ w)
        twist = np.linalg.solve(ck.grasp_transpose, ck.eta_jacobian[:, 2:] @ rates)
        np.testing.assert_allclose(fd, twist, atol=1e-7 * max(1.0, np.abs(twist).max()))


def test_initialize_measures_theta_from_the_base(near_singular):
    """initialize() of a rebased contact returns its angles (near theta' = 0)."""
    contact, eta, R_F, o_F, dl = near_singular
    new, eta_new = contact.rebased(eta)
    R_o, o_o = contact.object_pose(R_F, o_F, eta, dl)
    found = new.initialize(R_F, o_F, R_o, o_o, eta_guess=eta_new)
    np.testing.assert_allclose(new.surface.difference(found[:2], eta[:2]), 0.0, atol=1e-9)
    np.testing.assert_allclose(found[2:], 0.0, atol=1e-9)


def test_theta_base_is_checked_and_kept():
    surface = Sphere(0.1)
    with pytest.raises(InvalidInput, match="theta_base must be a rotation"):
        Contact("tip", surface, theta_base=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidInput, match="theta_base must be None for the planar"):
        Contact("tip", surface, ContactType.PLANAR_SLIDING, theta_base=rot_z(0.3))
    contact = Contact("tip", surface, theta_base=rot_z(0.3))
    assert contact.theta_base == tuple(map(tuple, rot_z(0.3).tolist()))
    assert contact == Contact("tip", surface, theta_base=rot_z(0.3))  # comparable, hashable
    assert hash(contact) == hash(Contact("tip", surface, theta_base=rot_z(0.3)))
    assert contact.with_type(ContactType.FIXED).theta_base == contact.theta_base
    assert contact.with_type(ContactType.PLANAR_FIXED).theta_base is None
    assert contact.with_theta_base(None).theta_base is None
    np.testing.assert_array_equal(Contact("tip", surface).base_rotation, np.eye(3))


# -- moving a contact to another chart of an atlas (the rounded box) ------------------------


@pytest.fixture
def beyond_switch():
    """A sliding contact on a corner of the box past the z belt's switch latitude."""
    rng = np.random.default_rng(37)
    v = 0.04 + 0.02 * (BOX.switch_latitude + 0.05)
    eta = np.array([0.065, v, 0.4, -0.6, 1.0])
    return Contact("tip", BOX), eta, random_rotation(rng), rng.normal(size=3) * 0.2, 3e-5


def test_recharted_contact_keeps_the_closure_map(beyond_switch):
    contact, eta, R_F, o_F, dl = beyond_switch
    assert contact.surface.needs_rechart(eta[:2])
    chart = BOX.chart_for(BOX.point(eta[:2]))
    new, eta_new = contact.recharted(eta, chart)
    assert new.surface is chart and chart.axis != "z"
    assert not chart.needs_rechart(eta_new[:2])
    np.testing.assert_allclose(chart.point(eta_new[:2]), BOX.point(eta[:2]), atol=1e-15)
    before, after = contact.kinematics(R_F, o_F, eta, dl), new.kinematics(R_F, o_F, eta_new, dl)
    for name in ("rotation_object", "position_object", "contact_point", "contact_normal"):
        np.testing.assert_allclose(getattr(after, name), getattr(before, name), atol=1e-15)
    np.testing.assert_allclose(after.grasp_transpose, before.grasp_transpose, atol=1e-15)
    # the new xi and theta columns span the same object twists (6 x 5, full rank)
    both = np.hstack([before.eta_jacobian, after.eta_jacobian])
    assert np.linalg.matrix_rank(both, tol=1e-9) == np.linalg.matrix_rank(before.eta_jacobian)
    with pytest.raises(InvalidInput, match="change charts"):
        contact.with_type(ContactType.PLANAR_SLIDING).recharted(eta, chart)


def test_finite_differences_across_a_chart_switch(beyond_switch):
    """A slide across the switch: the minus side in the old chart, the plus side in the new."""
    contact, eta, R_F, o_F, dl = beyond_switch
    chart = BOX.chart_for(BOX.point(eta[:2]))
    new, eta_new = contact.recharted(eta, chart)
    d = np.random.default_rng(38).normal(size=5) * np.array([0.01, 0.01, 1.0, 1.0, 1.0])

    def in_new_chart(e):
        """eta of the old chart re-expressed in the new contact's coordinates."""
        sp_old = BOX.evaluate(e[:2])
        xi = chart.project(sp_old.point)
        R = contact.base_rotation @ euler_xyz(e[2:]) @ sp_old.gauss_frame.T
        R_cf = new.base_rotation.T @ R @ chart.evaluate(xi).gauss_frame
        return np.array([*xi, *euler_xyz_from_matrix(R_cf, eta_new[2:])])

    h = 1e-6
    R_plus, p_plus = new.object_pose(R_F, o_F, in_new_chart(eta + h * d), dl)
    R_minus, p_minus = contact.object_pose(R_F, o_F, eta - h * d, dl)
    fd = np.concatenate([(p_plus - p_minus) / (2 * h), log3(R_plus @ R_minus.T) / (2 * h)])
    d_new = (in_new_chart(eta + h * d) - in_new_chart(eta - h * d)) / (2 * h)
    for c, e, rates in ((contact, eta, d), (new, eta_new, d_new)):
        ck = c.kinematics(R_F, o_F, e, dl)
        twist = np.linalg.solve(ck.grasp_transpose, ck.eta_jacobian @ rates)
        np.testing.assert_allclose(fd, twist, atol=1e-7 * max(1.0, np.abs(twist).max()))
    ck = new.kinematics(R_F, o_F, eta_new, dl)  # and eq. 9 in the new chart, column by column
    for j in range(5):

        def moved(s, j=j):
            shifted = eta_new.copy()
            shifted[j] += s
            return new.object_pose(R_F, o_F, shifted, dl)

        predicted = np.linalg.solve(ck.grasp_transpose, ck.eta_jacobian[:, j])
        np.testing.assert_allclose(
            pose_derivative(moved), predicted, atol=1e-7 * max(1, np.abs(predicted).max())
        )
