"""The grasp in 3-D on Alex (``alex_psyonic_hands``: coupled fingers, 29 coordinates).

Six closure rows per contact, pad frames, the Euler re-basing, the classification and the
residuals of eqs. 22-23, on each surface type, with contacts on the thumb, index and middle
pads of both hands: the sphere grasp of the default posture (ALEX.md section 2) and the
spheroid hand-over placement B (ALEX.md section 6). Jacobians are checked by central
differences (seeded perturbations of ``q~``).
"""

import math

import numpy as np
import pytest

from wbqp.errors import InvalidInput, UnknownFrame
from wbqp.model.contact import Contact, ContactType
from wbqp.model.grasp import SPATIAL_TWIST_ROWS, Grasp
from wbqp.model.profile import PadFrame
from wbqp.model.rotations import (
    euler_xyz,
    euler_xyz_from_matrix,
    euler_xyz_rate_matrix,
    log3,
    rot_x,
    rot_y,
    rot_z,
)
from wbqp.model.state import SystemState
from wbqp.model.surfaces import Cylinder, RoundedBox, Sphere, Spheroid

H = 1e-6
TIPS = tuple(
    f"{side}_{finger}_anchor"
    for side in ("Left", "Right")
    for finger in ("thumb", "index", "middle")
)
SPHERE_CENTRE = np.array([0.45, 0.0, 0.30])

# ALEX.md section 6, placement B: the spheroid's pose (rotation rows given to 3 decimals,
# orthonormalised here) and the joint values (finger q2 on the coupling curve).
_ROWS = np.array([(0.046, 0.686, -0.726), (0.515, 0.607, 0.606), (0.856, -0.402, -0.325)])
_U, _, _VT = np.linalg.svd(_ROWS)
SPHEROID_ROTATION = _U @ _VT
SPHEROID_CENTRE = np.array([0.4445, 0.0173, 0.3180])
_ARM = ("ShoulderPitch", "ShoulderRoll", "ShoulderYaw", "ElbowPitch", "WristYaw", "WristRoll")
_HAND = ("index_q1", "middle_q1", "ring_q1", "pinky_q1", "thumb_q1", "thumb_q2")
PLACEMENT_B = {
    "SpineYaw": -0.4041,
    "SpineRoll": -0.3149,
    "SpinePitch": 0.0055,
    **dict(
        zip(
            (f"Right{j}" for j in (*_ARM, "GripperYaw")),
            (-0.7499, 0.1405, 0.4791, -1.4146, -1.2108, -0.4380, -0.4279),
        )
    ),
    **dict(zip((f"Right_{j}" for j in _HAND), (0.4666, 0.5152, 0.5021, 0.5082, -1.1098, 0.4921))),
    **dict(
        zip(
            (f"Left{j}" for j in (*_ARM, "GripperYaw")),
            (-0.6507, 0.9451, -0.3908, -1.9648, 0.1019, -0.9053, -1.8195),
        )
    ),
    **dict(zip((f"Left_{j}" for j in _HAND), (0.4084, 0.4402, 0.4397, 1.1135, -1.5926, 0.4876))),
}


def placement_b(robot):
    q = np.zeros(robot.nq)
    for name, value in PLACEMENT_B.items():
        q[robot.joint_q_index(name)] = value
    return q


def make_state(grasp, q, R_o, p_o, dl=2e-5):
    eta = grasp.initial_eta(q, R_o, p_o)
    return SystemState.create(q, eta, np.full(len(grasp.contacts), dl), R_o, p_o)


def box_chart(box, R_o, p_o, robot, tip):
    """The chart of the box's atlas in which the tip's nearest surface point is lowest."""
    local = R_o.T @ (robot.frame_position(tip) - p_o)
    return box.with_axis(box.best_axis(local))


def setup(robot, name, kinds=None, pads=None):
    """(grasp, state) of a named case: the six pads on one object (sliding unless told)."""
    kinds = kinds or {}
    if name == "spheroid":
        q, R_o, p_o = placement_b(robot), SPHEROID_ROTATION, SPHEROID_CENTRE
        surfaces = dict.fromkeys(TIPS, Spheroid(0.035, 0.060))
    else:
        q, p_o = robot.default_posture(), SPHERE_CENTRE
        R_o = rot_y(math.pi / 2) if name == "cylinder" else rot_z(0.3) @ rot_x(0.2)
        if name == "sphere":
            surfaces = dict.fromkeys(TIPS, Sphere(0.10))
        elif name == "cylinder":  # axis along world x, the hands on its sides
            surfaces = dict.fromkeys(TIPS, Cylinder(0.10, 0.40))
        else:  # a 160 x 200 x 160 mm rounded box, each contact in its best chart
            robot.update(q)
            box = RoundedBox(0.02, 0.04, 0.02, 0.06)
            surfaces = {tip: box_chart(box, R_o, p_o, robot, tip) for tip in TIPS}
    contacts = [Contact(tip, surfaces[tip], kinds.get(tip, ContactType.SLIDING)) for tip in TIPS]
    grasp = Grasp(robot, contacts, twist_rows=SPATIAL_TWIST_ROWS, pads=pads)
    return grasp, make_state(grasp, q, R_o, p_o)


SURFACE_CASES = ("sphere", "spheroid", "cylinder", "rounded_box")


def chain_poses(grasp, state):
    return [(ck.rotation_object, ck.position_object) for ck in grasp.evaluate(state).contacts]


def perturbed(grasp, state, seed, count=2, scale=0.01):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield grasp.unpack(state, grasp.pack(state) + rng.normal(scale=scale, size=grasp.n))


def twist_between(plus, minus, h=H):
    (R1, p1), (R2, p2) = plus, minus
    return np.concatenate([(p1 - p2) / (2 * h), log3(R1 @ R2.T) / (2 * h)])


def extended_jacobian_error(grasp, state):
    """max |G_i^T (central-difference twist of chain i) - J~ column| over chains and columns."""
    gk = grasp.evaluate(state)
    x0 = grasp.pack(state)
    worst = 0.0
    for j in range(grasp.n):
        step = np.zeros(grasp.n)
        step[j] = H
        plus = chain_poses(grasp, grasp.unpack(state, x0 + step))
        minus = chain_poses(grasp, grasp.unpack(state, x0 - step))
        for r, pair in enumerate(zip(plus, minus)):
            block = slice(6 * r, 6 * r + 6)
            fd = gk.grasp_transpose[block] @ twist_between(*pair)
            worst = max(worst, float(np.abs(fd - gk.jacobian[block, j]).max()))
    return worst


# -- sizes and the extended Jacobian (eq. 11) ------------------------------------------------


def test_six_closure_rows_per_contact_over_29_coordinates(alex):
    grasp, state = setup(alex, "sphere")
    assert alex.nq == alex.nv == 29
    gk = grasp.evaluate(state)
    assert grasp.n == 29 + 6 * 5
    assert gk.jacobian.shape == (36, 59) and gk.grasp_transpose.shape == (36, 6)
    np.testing.assert_array_equal(grasp.rows(), np.arange(36))
    assert grasp.variable_names()[29:31] == ["Left_thumb_anchor.u", "Left_thumb_anchor.v"]


@pytest.mark.parametrize("name", SURFACE_CASES)
def test_extended_jacobian_matches_finite_differences(alex, name):
    """J~ dq~ = G^T dv_o through every chain (eq. 11): joints (coupled), xi and theta."""
    grasp, state0 = setup(alex, name)
    for state in perturbed(grasp, state0, seed=SURFACE_CASES.index(name)):
        assert extended_jacobian_error(grasp, state) < 1e-7


def test_rounded_box_contacts_use_three_charts_on_sides_and_rims(alex):
    """The box case puts contacts in all three belts, on flats, edges and corners."""
    grasp, state = setup(alex, "rounded_box")
    assert {c.surface.axis for c in grasp.contacts} == {"x", "y", "z"}
    rims = [abs(e[1]) > c.surface._half_height for c, e in zip(grasp.contacts, state.eta)]
    assert 0 < sum(rims) < len(rims)
    for contact, eta in zip(grasp.contacts, state.eta):
        assert abs(contact.surface.evaluate(eta[:2]).normal[contact.surface._perm[2]]) < 0.58


def test_extended_jacobian_of_fixed_and_sliding_contacts(alex):
    """Right hand fixed (theta free only), left hand sliding, on the spheroid."""
    kinds = {tip: ContactType.FIXED for tip in TIPS if tip.startswith("Right")}
    grasp, state0 = setup(alex, "spheroid", kinds)
    assert grasp.n == 29 + 3 * 5 + 3 * 3
    for state in perturbed(grasp, state0, seed=31):
        assert extended_jacobian_error(grasp, state) < 1e-7


def test_spheroid_placement_b_is_on_the_surface(alex):
    """ALEX.md section 6, B: the pads on the spheroid, facing it within 15.3 deg.

    Each pad origin is within 0.1 mm of its foot point on the surface (the table's rotation is
    rounded to 3 decimals), and ``xi`` from the geometry is that foot of the perpendicular.
    """
    grasp, state = setup(alex, "spheroid")
    alex.update(state.q)
    R_o, p_o = state.object_rotation, state.object_position
    for tip, contact, eta in zip(TIPS, grasp.contacts, state.eta):
        sp = contact.surface.evaluate(eta[:2])
        R_P, o_P = grasp.pad_pose(tip)
        offset = o_P - (p_o + R_o @ sp.point)
        assert np.linalg.norm(offset) < 1e-4
        assert np.abs(offset @ (R_o @ sp.c_xi)).max() < 1e-15  # perpendicular to the surface
        facing = -(R_o @ sp.normal) @ R_P[:, 2]
        assert math.degrees(math.acos(facing)) < 15.3


# -- pad frames ------------------------------------------------------------------------------


def test_pad_frames_come_from_the_profile(alex):
    grasp, state = setup(alex, "sphere")
    alex.update(state.q)
    for tip in TIPS:
        R_F, o_F = alex.frame_pose(tip)
        R_P, o_P = grasp.pad_pose(tip)
        pad = alex.profile.pad_frame(tip)
        np.testing.assert_allclose(R_P, R_F @ pad.rotation, atol=1e-15)
        np.testing.assert_allclose(o_P, o_F, atol=0)  # Alex's pads have no offset
        np.testing.assert_allclose(R_P[:, 2], R_F @ pad.normal, atol=1e-15)
        assert abs(R_F[:, 2] @ R_P[:, 2]) < 0.9  # the pad normal is not the frame's z axis
        np.testing.assert_array_equal(grasp.pad_jacobian(tip), alex.frame_jacobian(tip))
    # the pads face the sphere: the contact normal is within 25 deg of minus the pad normal
    for tip, ck in zip(TIPS, grasp.evaluate(state).contacts):
        assert -ck.contact_normal @ grasp.pad_pose(tip)[0][:, 2] > math.cos(math.radians(25))


def test_pad_rotation_keeps_the_euler_angles_off_the_singularity(alex):
    """theta = 0 is the pad frame; at the sphere grasp |sin(theta2)| = |x_P . n| stays small."""
    grasp, state = setup(alex, "sphere")
    bare = Grasp(alex, grasp.contacts, pads={})  # the anchor frames' own axes
    theta2 = state.eta[:, 3]
    assert np.all(np.abs(np.cos(theta2)) > 0.9)
    assert not any(c.needs_rebase(e) for c, e in zip(grasp.contacts, state.eta))
    eta_bare = bare.initial_eta(state.q, state.object_rotation, state.object_position)
    assert np.abs(np.cos(eta_bare[:, 3])).min() < np.abs(np.cos(theta2)).min()


def pad_with_offset(tip):
    rotation = rot_x(0.4) @ rot_y(-0.3)
    return PadFrame(rotation, np.array([0.004, -0.002, 0.006]) if "thumb" in tip else np.zeros(3))


def test_pad_offset_jacobian_matches_finite_differences(alex):
    """J_P = [[I, -S(R_F p)], [0, I]] J_F: the pad origin's velocity and angular velocity."""
    pads = {tip: pad_with_offset(tip) for tip in TIPS}
    grasp, state = setup(alex, "sphere", pads=pads)
    q0 = state.q
    rng = np.random.default_rng(41)
    for tip in ("Left_thumb_anchor", "Right_thumb_anchor"):
        J = grasp.pad_jacobian(tip, q0)
        for j in rng.choice(alex.nv, size=8, replace=False):
            step = np.zeros(alex.nv)
            step[j] = H
            plus = grasp.pad_pose(tip, alex.integrate(q0, step))
            minus = grasp.pad_pose(tip, alex.integrate(q0, -step))
            np.testing.assert_allclose(twist_between(plus, minus), J[:, j], atol=1e-8)
        R_F, o_F = alex.frame_pose(tip, q0)
        np.testing.assert_allclose(grasp.pad_pose(tip)[1], o_F + R_F @ pads[tip].offset, atol=1e-15)
    for state_k in perturbed(grasp, state, seed=43, count=1):
        assert extended_jacobian_error(grasp, state_k) < 1e-7


def test_pads_must_name_fingertips(alex):
    with pytest.raises(UnknownFrame, match="Left_palm"):
        Grasp(alex, [Contact(TIPS[0], Sphere(0.1))], pads={"Left_palm": PadFrame.identity()})


def test_planar_contact_types_use_only_the_pad_offset(planar_robot):
    """The planar robot's pads turn z into the plane; planar types keep the tip's rotation."""
    from wbqp.model.case_study import case_grasp

    grasp = case_grasp(planar_robot, holding=("tip_1",), sliding=("tip_2",))
    assert not np.allclose(planar_robot.profile.pad_frame("tip_1").rotation, np.eye(3))
    assert all(r is None for r in grasp._pad_rotations)
    spatial = Grasp(planar_robot, [Contact("tip_1", Sphere(0.1))])
    assert spatial._pad_rotations[0] is not None


# -- re-basing the Euler angles ----------------------------------------------------------------


def near_singular_state(grasp, state, seed):
    """The same grasp with every contact's angles set to |cos(theta2)| in [0.3, 0.45]."""
    rng = np.random.default_rng(seed)
    eta = state.eta.copy()
    for i in range(len(grasp.contacts)):
        sign = rng.choice([-1.0, 1.0])
        eta[i, 2:] = (
            rng.uniform(-2, 2),
            sign * math.acos(rng.uniform(0.3, 0.45)),
            rng.uniform(-2, 2),
        )
    return state.replace(eta=eta)


@pytest.mark.parametrize("name", SURFACE_CASES)
def test_rebasing_keeps_every_chain_and_jacobian(alex, name):
    """Across the re-basing: same poses, G^T, joint and xi columns; theta columns mapped."""
    grasp, state0 = setup(alex, name)
    state = near_singular_state(grasp, state0, seed=51 + SURFACE_CASES.index(name))
    new_grasp, new_state = grasp.rebased(state)
    assert new_grasp is not grasp
    assert all(c.theta_base is not None for c in new_grasp.contacts)
    np.testing.assert_array_equal(new_state.eta[:, 2:], 0.0)
    np.testing.assert_array_equal(new_state.eta[:, :2], state.eta[:, :2])
    old, new = grasp.evaluate(state), new_grasp.evaluate(new_state)
    for a, b in zip(old.contacts, new.contacts):
        np.testing.assert_allclose(b.rotation_object, a.rotation_object, atol=1e-15)
        np.testing.assert_allclose(b.position_object, a.position_object, atol=1e-15)
    np.testing.assert_allclose(new.grasp_transpose, old.grasp_transpose, atol=1e-15)
    theta_columns = [grasp.eta_offsets[i] + j for i in grasp.active_indices for j in (2, 3, 4)]
    others = [k for k in range(grasp.n) if k not in theta_columns]
    np.testing.assert_allclose(new.jacobian[:, others], old.jacobian[:, others], atol=1e-15)
    for i in grasp.active_indices:
        c_old, c_new = grasp.contacts[i], new_grasp.contacts[i]
        left = c_old.base_rotation @ euler_xyz_rate_matrix(state.eta[i, 2:])
        right = c_new.base_rotation @ euler_xyz_rate_matrix(new_state.eta[i, 2:])
        cols = slice(grasp.eta_offsets[i] + 2, grasp.eta_offsets[i] + 5)
        np.testing.assert_allclose(
            new.jacobian[:, cols], old.jacobian[:, cols] @ np.linalg.solve(left, right), atol=1e-14
        )
    assert (
        np.abs(new_grasp.object_pose_errors(new_state) - grasp.object_pose_errors(state)).max()
        < 1e-14
    )
    assert extended_jacobian_error(new_grasp, new_state) < 1e-7
    assert extended_jacobian_error(grasp, state) < 1e-7


def test_finite_differences_across_a_rebasing_on_alex(alex):
    """A straight move in q~ that crosses the threshold: minus side old angles, plus side new.

    The configuration at ``+h`` is converted to the re-based angles (same ``R_cf``); the
    central difference of each chain's pose is ``J~ d`` in the old coordinates and
    ``J~' d'`` in the new (``d'`` the same rates in the new angles).
    """
    grasp, state0 = setup(alex, "spheroid")
    state = near_singular_state(grasp, state0, seed=61)
    new_grasp, new_state = grasp.rebased(state)
    d = np.random.default_rng(62).normal(size=grasp.n)
    x0 = grasp.pack(state)

    def converted(x):
        """The old-coordinates point x in the new grasp's coordinates."""
        moved = grasp.unpack(state, x)
        eta = moved.eta.copy()
        for i, (c_old, c_new) in enumerate(zip(grasp.contacts, new_grasp.contacts)):
            R_cf = c_old.base_rotation @ euler_xyz(eta[i, 2:])
            eta[i, 2:] = euler_xyz_from_matrix(c_new.base_rotation.T @ R_cf, new_state.eta[i, 2:])
        return moved.replace(eta=eta)

    plus = chain_poses(new_grasp, converted(x0 + H * d))
    minus = chain_poses(grasp, grasp.unpack(state, x0 - H * d))
    old, new = grasp.evaluate(state), new_grasp.evaluate(new_state)
    d_new = new_grasp.pack(converted(x0 + H * d)) - new_grasp.pack(converted(x0 - H * d))
    d_new /= 2 * H
    for r, pair in enumerate(zip(plus, minus)):
        block = slice(6 * r, 6 * r + 6)
        fd = old.grasp_transpose[block] @ twist_between(*pair)
        scale = max(1.0, float(np.abs(fd).max()))
        np.testing.assert_allclose(fd, old.jacobian[block] @ d, atol=1e-7 * scale)
        np.testing.assert_allclose(fd, new.jacobian[block] @ d_new, atol=1e-7 * scale)


def test_rebasing_is_a_no_op_when_not_needed(alex, planar_robot):
    grasp, state = setup(alex, "sphere")
    same_grasp, same_state = grasp.rebased(state)
    assert same_grasp is grasp and same_state is state
    from wbqp.model.case_study import case_grasp, case_start_configuration

    planar = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    q = case_start_configuration()
    eta = planar.initial_eta(q, np.eye(3), np.zeros(3))
    eta[:, 3] = math.pi / 2  # singular for a spatial contact, not for a planar one
    planar_state = SystemState.create(q, eta, np.zeros(4))
    got = planar.rebased(planar_state)
    assert got[0] is planar and got[1] is planar_state
    with pytest.raises(InvalidInput, match="threshold"):
        grasp.rebased(state, threshold=0.0)


def test_rebasing_moves_a_contact_past_the_switch_latitude_to_another_chart(alex):
    """Rounded box: a contact slid onto a rim past the switch gets the best chart."""
    grasp, state = setup(alex, "rounded_box")
    i = next(k for k, c in enumerate(grasp.contacts) if c.surface.axis == "z")
    chart = grasp.contacts[i].surface
    eta = state.eta.copy()
    eta[i, 1] = chart._half_height + chart.radius * (chart.switch_latitude + 0.05)
    state = state.replace(eta=eta)
    new_grasp, new_state = grasp.rebased(state)
    moved = new_grasp.contacts[i].surface
    assert moved is not chart and moved is chart.chart_for(chart.point(eta[i, :2]))
    assert [c.surface for k, c in enumerate(new_grasp.contacts) if k != i] == [
        c.surface for k, c in enumerate(grasp.contacts) if k != i
    ]
    for a, b in zip(chain_poses(grasp, state), chain_poses(new_grasp, new_state)):
        np.testing.assert_allclose(b[0], a[0], atol=1e-15)
        np.testing.assert_allclose(b[1], a[1], atol=1e-15)
    assert extended_jacobian_error(new_grasp, new_state) < 1e-7
    assert new_grasp.rebased(new_state)[0] is new_grasp  # settled: latitude now <= 35.3 deg


def test_rebased_grasp_keeps_its_bases_through_changes(alex):
    grasp, state0 = setup(alex, "sphere")
    new_grasp, new_state = grasp.rebased(near_singular_state(grasp, state0, seed=71))
    tip = TIPS[1]
    base = new_grasp.contacts[1].theta_base
    assert new_grasp.with_active(tip, False).with_active(tip, True).contacts[1].theta_base == base
    assert new_grasp.with_type(tip, ContactType.FIXED).contacts[1].theta_base == base
    # a re-initialisation measures theta from the base: it finds the re-based angles again
    alex.update(new_state.q)
    for i, (R_o, p_o) in enumerate(chain_poses(new_grasp, new_state)):
        contact, (R_P, o_P) = new_grasp.contacts[i], new_grasp.pad_pose(TIPS[i])
        eta = contact.initialize(R_P, o_P, R_o, p_o, eta_guess=new_state.eta[i])
        np.testing.assert_allclose(eta, new_state.eta[i], atol=1e-9)


# -- classification (section II-C) -------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "indeterminacy"),
    [("sphere", 3), ("spheroid", 1), ("cylinder", 2)],
)
def test_six_sliding_contacts_leave_the_surface_symmetries(alex, name, indeterminacy):
    """Locked joints: the object can still turn about a sphere's centre, a spheroid's axis, and
    turn about and slide along a cylinder's axis (each contact stops only the normal push)."""
    grasp, state = setup(alex, name)
    kind = grasp.classify(state)
    assert kind.indeterminacy == indeterminacy
    assert kind.indeterminate
    # extended fingers: 12 (thumb) or 11 (finger: one coupled driver) joints + 5 eta, rank 6
    assert kind.finger_redundancy == (11, 10, 10, 11, 10, 10)
    assert kind.redundant


def test_rounded_box_held_by_six_sliding_contacts_is_determinate(alex):
    grasp, state = setup(alex, "rounded_box")
    assert grasp.classify(state).indeterminacy == 0


def test_fixed_contacts_lock_the_object(alex):
    """Ball-and-socket contacts (theta free): two leave the turn about their line, three none."""
    one_hand = [Contact(tip, Sphere(0.10), ContactType.FIXED) for tip in TIPS[:3]]
    q = alex.default_posture()
    R_o = np.eye(3)
    for count, expected in ((1, 3), (2, 1), (3, 0)):
        grasp = Grasp(alex, one_hand[:count])
        state = make_state(grasp, q, R_o, SPHERE_CENTRE)
        kind = grasp.classify(state)
        assert kind.indeterminacy == expected
        assert kind.finger_redundancy == (12 + 3 - 6, 11 + 3 - 6, 11 + 3 - 6)[:count]
    single = Grasp(alex, [Contact(TIPS[1], Sphere(0.10))])
    assert single.classify(make_state(single, q, R_o, SPHERE_CENTRE)).indeterminacy == 5


# -- the residuals of eqs. 22-23 -------------------------------------------------------------------


@pytest.mark.parametrize("name", SURFACE_CASES)
def test_residual_gradients_match_finite_differences_in_3d(alex, name):
    grasp, state0 = setup(alex, name)
    for state in perturbed(grasp, state0, seed=81 + SURFACE_CASES.index(name), count=1):
        for scale in (1.0, 0.06):
            g_f, g_m = grasp.residual_gradients(state, scale)
            x0 = grasp.pack(state)
            fd = np.zeros((2, grasp.n))
            for j in range(grasp.n):
                step = np.zeros(grasp.n)
                step[j] = H
                ep = grasp.residuals(grasp.unpack(state, x0 + step), scale)
                em = grasp.residuals(grasp.unpack(state, x0 - step), scale)
                fd[:, j] = (np.array(ep) - np.array(em)) / (2 * H)
            np.testing.assert_allclose(fd[0], g_f, atol=1e-8 * max(1.0, np.abs(g_f).max()))
            np.testing.assert_allclose(fd[1], g_m, atol=1e-8 * max(1.0, np.abs(g_m).max()))


def test_residuals_in_3d(alex):
    """f = sum n_i, m = sum c_i x n_i (object frame): u and v columns; zero moment on a sphere."""
    for name in ("spheroid", "rounded_box", "sphere"):
        grasp, state = setup(alex, name)
        gk = grasp.evaluate(state)
        f = sum(ck.normal_object_frame for ck in gk.contacts)
        m = sum(np.cross(ck.point_object_frame, ck.normal_object_frame) for ck in gk.contacts)
        eps_f, eps_m = grasp.residuals(state)
        assert eps_f == pytest.approx(0.5 * f @ f, abs=1e-15)
        assert eps_m == pytest.approx(0.5 * m @ m, abs=1e-18)
        _, J_f, _, J_m = grasp.residual_vectors(state)
        u_cols = [grasp.eta_offsets[i] for i in grasp.active_indices]
        slopes = (
            np.linalg.norm(J_f[:, u_cols], axis=0),
            np.linalg.norm(J_f[:, 1 + np.array(u_cols)], axis=0),
        )
        if name == "rounded_box":  # flat pieces: u enters on the edges, v on the rims
            assert slopes[0].max() > 1.0 and slopes[1].max() > 1.0
            assert slopes[0].min() == 0.0  # a contact on a face
        else:  # curved both ways: both chart coordinates of every contact enter
            assert slopes[0].min() > 0.1 and slopes[1].min() > 0.1
        if name == "sphere":  # every normal passes through the centre
            assert eps_m < 1e-30 and np.abs(J_m).max() < 1e-15
        else:
            assert eps_m > 1e-8 and np.abs(J_m).max() > 1e-3


def test_with_contact_replaces_one_contact(alex):
    grasp, _ = setup(alex, "rounded_box")
    tip = TIPS[2]
    other = grasp.contacts[2].surface.with_axis("x")
    changed = grasp.with_contact(tip, Contact(tip, other))
    assert changed.contacts[2].surface is other
    assert changed.contacts[:2] == grasp.contacts[:2]
    for a, b in zip(changed.pad_frames, grasp.pad_frames):
        np.testing.assert_array_equal(a.rotation, b.rotation)
    with pytest.raises(InvalidInput, match="got a contact of"):
        grasp.with_contact(tip, Contact(TIPS[0], other))


def test_the_controller_rebases_between_ticks(alex):
    """Controller.step re-bases a contact near det H = 0 before solving, and goes on with it."""
    from wbqp.control import Controller, TaskStack
    from wbqp.tasks import ObjectPoseTask

    grasp, state0 = setup(alex, "sphere")
    state = near_singular_state(grasp, state0, seed=77)
    controller = Controller(grasp, TaskStack([ObjectPoseTask(gain=10.0)]), dt=0.01)
    controller.reset(state.q, state.object_rotation, state.object_position, eta=state.eta)
    errors_before = grasp.object_pose_errors(controller.state)
    command = controller.step()
    assert command.diagnostics.status.startswith("solved")
    assert controller.grasp is not grasp
    assert all(c.theta_base is not None for c in controller.grasp.contacts)
    assert np.all(np.abs(np.cos(controller.state.eta[:, 3])) > 0.9)  # far from the singularity
    errors_after = controller.grasp.object_pose_errors(controller.state)
    assert np.abs(errors_after).max() <= np.abs(errors_before).max() + 1e-12
