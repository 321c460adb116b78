"""The tick's fast paths against the reference (array) formulas they replace.

Surface geometry, contact kinematics, rotations and residuals are written out on floats for
speed; these tests keep the original numpy formulas as references and compare to round-off.
"""

import numpy as np
import pinocchio as pin
import pytest

from tests.helpers import make_state
from wbqp.errors import ChartDomainError, InvalidInput
from wbqp.model.case_study import case_grasp, case_start_configuration
from wbqp.model.contact import Contact, ContactType
from wbqp.model.robot import Robot
from wbqp.model.rotations import (
    euler_xyz,
    euler_xyz_rate_matrix,
    matrix_from_quaternion,
    quaternion_from_matrix,
    rot_x,
    rot_y,
    rot_z,
    skew,
)
from wbqp.model.surfaces import Cylinder, RoundedBox, RoundedRectangle, Sphere, Spheroid

SURFACES = [
    RoundedRectangle(0.05, 0.02, 0.02, 0.04),
    Sphere(0.1),
    Spheroid(0.1, 0.06),
    Cylinder(0.05, 0.2),
    RoundedBox(0.03, 0.05, 0.04, 0.02),
    RoundedBox(0.03, 0.05, 0.04, 0.02, axis="x"),
]
TOL = 1e-13


def reference_geometry(surface, xi):
    """The original ``Surface.evaluate`` (np.cross, column_stack, matrix products)."""
    xi = surface.wrap(xi)
    d = surface.chart_derivatives(xi)
    len_u, len_v = float(np.linalg.norm(d.c_u)), float(np.linalg.norm(d.c_v))
    x, y = d.c_u / len_u, d.c_v / len_v
    m = np.cross(d.c_u, d.c_v)
    len_m = float(np.linalg.norm(m))
    n = m / len_m

    def tangent(unit, length, second):
        return (second - unit * float(unit @ second)) / length

    dm = (
        np.cross(d.c_uu, d.c_v) + np.cross(d.c_u, d.c_uv),
        np.cross(d.c_uv, d.c_v) + np.cross(d.c_u, d.c_vv),
    )
    dn = np.column_stack([tangent(n, len_m, dm_k) for dm_k in dm])
    dx = (tangent(x, len_u, d.c_uu), tangent(x, len_u, d.c_uv))
    dy = (tangent(y, len_v, d.c_uv), tangent(y, len_v, d.c_vv))
    dR = np.array([np.column_stack([dx[k], dy[k], dn[:, k]]) for k in range(2)])
    M_inv = np.diag([1.0 / len_u, 1.0 / len_v])
    R = np.column_stack([x, y, n])
    omega = np.array([[W[2, 1], W[0, 2], W[1, 0]] for W in (dR[k] @ R.T for k in range(2))]).T
    return {
        "xi": xi,
        "point": d.c,
        "c_xi": np.column_stack([d.c_u, d.c_v]),
        "normal": n,
        "normal_derivative": dn,
        "gauss_frame": R,
        "gauss_frame_derivative": dR,
        "metric": np.diag([len_u, len_v]),
        "curvature": np.column_stack([x, y]).T @ dn @ M_inv,
        "torsion": (y @ np.column_stack(dx) @ M_inv).reshape(1, 2),
        "frame_angular_jacobian": omega,
    }


def reference_kinematics(contact, R_F, o_F, eta, dl):
    """The original ``Contact.kinematics`` on numpy arrays."""
    sp = reference_geometry(contact.surface, eta[:2])
    theta = eta[2:]
    base = contact.base_rotation  # R_cf = R_base Rx Ry Rz, J_theta = [0; R_F R_base H]
    R_cf = base @ rot_x(theta[0]) @ rot_y(theta[1]) @ rot_z(theta[2])
    R_o = R_F @ R_cf @ sp["gauss_frame"].T
    arm = contact.rest_length - dl
    o_o = o_F - R_o @ (sp["point"] + arm * sp["normal"])
    G_T = np.eye(6)
    G_T[:3, 3:] = -skew(o_F - o_o)
    J_xi = np.vstack(
        [
            R_o @ (sp["c_xi"] + arm * sp["normal_derivative"]),
            R_o @ sp["frame_angular_jacobian"],
        ]
    )
    Rx = rot_x(theta[0])
    H = np.column_stack([[1.0, 0.0, 0.0], Rx[:, 1], (Rx @ rot_y(theta[1]))[:, 2]])
    J_theta = np.vstack([np.zeros((3, 3)), R_F @ base @ H])
    normal = R_o @ sp["normal"]
    return {
        "rotation_object": R_o,
        "position_object": o_o,
        "contact_point": o_o + R_o @ sp["point"],
        "contact_normal": normal,
        "point_object_frame": sp["point"],
        "normal_object_frame": sp["normal"],
        "c_xi": sp["c_xi"],
        "dn_xi": sp["normal_derivative"],
        "grasp_transpose": G_T,
        "eta_jacobian": np.hstack([-J_xi, J_theta]),
        "compression_jacobian": np.concatenate([normal, np.zeros(3)]),
    }


def random_xi(surface, rng):
    u_axis, v_axis = surface.axes
    return np.array(
        [
            rng.uniform(u_axis.lower, u_axis.upper),
            rng.uniform(v_axis.lower + 1e-3, v_axis.upper - 1e-3),
        ]
    )


@pytest.mark.parametrize("surface", SURFACES, ids=lambda s: type(s).__name__)
def test_surface_evaluate_matches_the_array_formulas(surface):
    rng = np.random.default_rng(3)
    samples = [random_xi(surface, rng) for _ in range(40)]
    if isinstance(surface, RoundedRectangle):  # every segment start, and across the period
        samples += [np.array([u, 0.0]) for u in surface._starts] + [
            np.array([surface.perimeter + 0.01, 0.0]),
            np.array([-0.01, 0.0]),
        ]
    for xi in samples:
        sp, ref = surface.evaluate(xi), reference_geometry(surface, xi)
        for name, value in ref.items():
            np.testing.assert_allclose(getattr(sp, name), value, rtol=0, atol=TOL, err_msg=name)


def test_rounded_rectangle_curve_matches_searchsorted():
    surface = SURFACES[0]
    for u in np.linspace(0.0, surface.perimeter, 97):
        index = max(int(np.searchsorted(surface._starts, u, side="right")) - 1, 0)
        seg = surface._segments[index]
        p, t, dt = surface.curve(float(u))
        s = u - seg.start_u
        if seg.is_arc:
            angle = seg.direction[0] + s / seg.direction[1]
            radial = np.array([np.cos(angle), np.sin(angle)])
            expected = (
                np.array(seg.origin) + seg.direction[1] * radial,
                np.array([-radial[1], radial[0]]),
                -radial / seg.direction[1],
            )
        else:
            direction = np.array(seg.direction)
            expected = (np.array(seg.origin) + s * direction, direction, np.zeros(2))
        for got, want in zip((p, t, dt), expected):
            np.testing.assert_allclose(got, want, rtol=0, atol=TOL)


def test_wrap_fast_path_still_checks():
    surface = SURFACES[0]
    with pytest.raises(InvalidInput):
        surface.wrap(np.array([np.nan, 0.0]))
    with pytest.raises(ChartDomainError):
        surface.wrap(np.array([0.0, 1.0]))
    np.testing.assert_allclose(surface.wrap([surface.perimeter + 0.01, 0.0]), [0.01, 0.0])


@pytest.mark.parametrize("surface", SURFACES, ids=lambda s: type(s).__name__)
@pytest.mark.parametrize(
    ("kind", "based"),
    [(kind, False) for kind in ContactType]
    + [(kind, True) for kind in ContactType if not kind.planar],  # planar types have no base
)
def test_contact_kinematics_match_the_array_formulas(surface, kind, based):
    rng = np.random.default_rng(5)
    base = rot_z(0.4) @ rot_x(-1.1) @ rot_y(2.0) if based else None
    contact = Contact("tip", surface, kind, theta_base=base)
    for _ in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        R_F = q * np.sign(np.linalg.det(q))
        o_F = rng.normal(scale=0.1, size=3)
        eta = np.concatenate([random_xi(surface, rng), rng.uniform(-1.2, 1.2, 3)])
        dl = float(rng.uniform(0.0, 1e-3))
        ck = contact.kinematics(R_F, o_F, eta, dl)
        for name, value in reference_kinematics(contact, R_F, o_F, eta, dl).items():
            np.testing.assert_allclose(getattr(ck, name), value, rtol=0, atol=TOL, err_msg=name)


def test_rotations_match_their_products():
    rng = np.random.default_rng(7)
    for theta in rng.uniform(-3.0, 3.0, size=(50, 3)):
        np.testing.assert_allclose(
            euler_xyz(theta), rot_x(theta[0]) @ rot_y(theta[1]) @ rot_z(theta[2]), atol=TOL
        )
        Rx = rot_x(theta[0])
        H = np.column_stack([[1.0, 0.0, 0.0], Rx[:, 1], (Rx @ rot_y(theta[1]))[:, 2]])
        np.testing.assert_allclose(euler_xyz_rate_matrix(theta), H, atol=TOL)
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=TOL)


def test_quaternion_matrix_is_pinocchios_and_its_float_formula_bit_for_bit():
    """``matrix_from_quaternion``: normalised first; Python floats give the bits that
    numpy's float64 scalars give on the same formula (signed zeros included)."""
    rng = np.random.default_rng(11)
    for trial in range(400):
        q = rng.normal(size=4) * rng.uniform(0.1, 10.0)
        if trial % 4 == 0:
            q[:2] = (-0.0, 0.0)  # a yaw, as the planar object's
        R = matrix_from_quaternion(q)
        x, y, z, w = q / np.linalg.norm(q)  # numpy scalars
        scalars = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        assert R.tobytes() == scalars.tobytes()
        unit = q / np.linalg.norm(q)
        expected = pin.Quaternion(unit[3], unit[0], unit[1], unit[2]).toRotationMatrix()
        np.testing.assert_allclose(R, expected, atol=TOL)
        np.testing.assert_allclose(quaternion_from_matrix(R), unit if unit[3] >= 0 else -unit,
                                   atol=TOL)  # fmt: skip


def test_grasp_evaluate_and_residuals_match_the_references(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    state = make_state(grasp, case_start_configuration())
    gk = grasp.evaluate(state)
    planar_robot.update(state.q)
    f, m = np.zeros(3), np.zeros(3)
    J_f, J_m = np.zeros((3, grasp.n)), np.zeros((3, grasp.n))
    for r, i in enumerate(grasp.active_indices):
        contact = grasp.contacts[i]
        R_F, o_F = planar_robot.frame_pose(contact.tip)
        ref = reference_kinematics(contact, R_F, o_F, state.eta[i], state.compression[i])
        for name, value in ref.items():
            np.testing.assert_allclose(getattr(gk.contacts[r], name), value, atol=TOL)
        c, n = ref["point_object_frame"], ref["normal_object_frame"]
        f += n
        m += np.cross(c, n) / 0.05
        start = grasp.eta_offsets[i]
        for j, k in enumerate(contact.free):
            if k < 2:
                J_f[:, start + j] = ref["dn_xi"][:, k]
                J_m[:, start + j] = (
                    skew(c) @ ref["dn_xi"][:, k] - skew(n) @ ref["c_xi"][:, k]
                ) / 0.05
    got = grasp.residual_vectors(state, 0.05)
    for value, want in zip(got, (f, J_f, m, J_m)):
        np.testing.assert_allclose(value, want, atol=1e-12)


def test_grasp_evaluate_still_rejects_a_non_finite_compression(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"))
    state = make_state(grasp, case_start_configuration())
    bad = state.replace(compression=np.full(len(grasp.contacts), np.nan))
    with pytest.raises(InvalidInput, match="compression"):
        grasp.evaluate(bad)


def test_robot_update_cache_follows_the_values(planar_robot):
    """The bitwise fast path of ``update`` recomputes on any change and still validates."""
    q = case_start_configuration()
    planar_robot.update(q)
    p = planar_robot.frame_position("tip_1")
    moved = q.copy()
    moved[0] += 1e-3
    planar_robot.update(moved)
    assert not np.allclose(planar_robot.frame_position("tip_1"), p)
    moved[0] = q[0]  # the same array, mutated back in place
    planar_robot.update(moved)
    np.testing.assert_array_equal(planar_robot.frame_position("tip_1"), p)
    with pytest.raises(InvalidInput):
        planar_robot.update(q.reshape(2, 7))
    with pytest.raises(InvalidInput):
        planar_robot.update(np.full(14, np.nan))
    planar_robot.update(list(q))
    np.testing.assert_array_equal(planar_robot.frame_position("tip_1"), p)


def test_frame_cache_is_what_pinocchio_gives_at_the_last_update(planar_robot):
    """``Robot._frame`` (one Pinocchio query per frame and update) against Pinocchio itself."""
    robot = planar_robot
    q = case_start_configuration()
    for shift in (0.0, 1e-3, 0.0):
        moved = q + shift
        robot.update(moved)
        for name in (*robot.fingertips, *robot.palms):
            frame_id = robot.frame_id(name)
            R, p, J = robot._frame(frame_id)
            placement = robot.data.oMf[frame_id]
            np.testing.assert_array_equal(R, placement.rotation)
            np.testing.assert_array_equal(p, placement.translation)
            expected = pin.getFrameJacobian(
                robot.model, robot.data, frame_id, pin.LOCAL_WORLD_ALIGNED
            )
            np.testing.assert_array_equal(J, expected)
            assert not J.flags.writeable
            jacobian = robot.frame_jacobian(name)
            jacobian[:] = 0.0  # callers get copies, never the cached arrays
            np.testing.assert_array_equal(robot._frame(frame_id)[2], expected)
    pin.computeJointJacobians(robot.model, robot.data, q + 0.2)  # behind the robot's back
    pin.updateFramePlacements(robot.model, robot.data)
    robot.invalidate()
    robot.update(q)
    np.testing.assert_array_equal(
        robot.frame_position("tip_1"), robot.data.oMf[robot.frame_id("tip_1")].translation
    )


def test_state_memo_computes_once_per_owner():
    state = make_state(
        case_grasp(Robot.load("planar_bimanual"), holding=("tip_1", "tip_2"), sliding=()),
        case_start_configuration(),
    )
    calls = []
    first, second = object(), object()
    assert state.memo("key", first, lambda: calls.append(1) or "a") == "a"
    assert state.memo("key", first, lambda: calls.append(2) or "b") == "a"
    assert state.memo("key", second, lambda: calls.append(3) or "c") == "c"
    assert calls == [1, 3]
    assert state.replace().memo("key", second, lambda: "d") == "d"  # a fresh cache


@pytest.mark.parametrize("rows", [(0, 1), (0, 1, 5), (5,), (0, 1, 3, 5)])
def test_manipulability_batch_matches_the_single_finger_path(planar_robot, rows):
    """``Robot._manipulability_batch`` (every chain side by side) against the per-finger path."""
    rng = np.random.default_rng(11)
    tips = planar_robot.fingertips
    for _ in range(6):
        q = rng.uniform(-1.5, 1.5, planar_robot.nq)
        planar_robot.update(q)
        ws, gradients, valid = planar_robot._manipulability_batch(tips, rows)
        assert gradients.shape == (len(tips), planar_robot.nv)
        for f, tip in enumerate(tips):
            w = planar_robot.manipulability(tip, rows)
            assert ws[f] == pytest.approx(w, rel=1e-13, abs=1e-15)
            if valid[f]:
                gradient = planar_robot.manipulability_gradient(tip, rows)
                scale = max(float(np.abs(gradient).max()), 1.0)
                np.testing.assert_allclose(gradients[f], gradient, rtol=0, atol=1e-13 * scale)
            else:  # singular (the planar robot's angular x row is zero): the single path raises
                with pytest.raises(InvalidInput, match="singular"):
                    planar_robot.manipulability_gradient(tip, rows)


def test_manipulability_task_reports_a_singular_finger_through_the_single_path(planar_robot):
    from wbqp.tasks import ManipulabilityTask

    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    state = make_state(grasp, case_start_configuration()).replace(q=np.zeros(planar_robot.nq))
    with pytest.raises(InvalidInput, match="singular"):
        ManipulabilityTask("tip_1", 0.0255).compute_rows(grasp, state)


def test_residual_vectors_of_both_scales_share_one_pass(planar_robot):
    grasp = case_grasp(planar_robot, holding=("tip_1", "tip_2"), sliding=("tip_3", "tip_4"))
    state = make_state(grasp, case_start_configuration())
    gk = grasp.evaluate(state)
    for scale in (1.0, 0.05, 1.0, 0.3):
        f, m = np.zeros(3), np.zeros(3)
        J_f, J_m = np.zeros((3, grasp.n)), np.zeros((3, grasp.n))
        for r, i in enumerate(grasp.active_indices):
            ck = gk.contacts[r]
            c, n = ck.point_object_frame, ck.normal_object_frame
            f += n
            m += np.cross(c, n) / scale
            start = grasp.eta_offsets[i]
            for j, k in enumerate(grasp.contacts[i].free):
                if k < 2:
                    J_f[:, start + j] = ck.dn_xi[:, k]
                    J_m[:, start + j] = (
                        np.cross(c, ck.dn_xi[:, k]) - np.cross(n, ck.c_xi[:, k])
                    ) / scale
        got = grasp.residual_vectors(state, scale)
        for value, want in zip(got, (f, J_f, m, J_m)):
            np.testing.assert_allclose(value, want, rtol=1e-14, atol=1e-14)
        got[0][:] = 7.0  # callers get fresh arrays, never the cached sums
    assert not np.any(grasp.residual_vectors(state)[0] == 7.0)


@pytest.mark.parametrize("surface", SURFACES)
def test_geometry_memo_returns_what_geometry_computes(surface):
    rng = np.random.default_rng(5)
    lows = [a.lower + 0.1 * a.period for a in surface.axes]
    highs = [a.upper - 0.1 * a.period for a in surface.axes]
    points = [surface.wrap(rng.uniform(lows, highs)) for _ in range(20)]
    for xi in points + points:  # the second round hits the memo (or a cleared one)
        assert surface._geometry_memo(xi) == surface._geometry(xi)


@pytest.mark.parametrize("robot_name", ["planar_robot", "alex"])
def test_frame_positions_and_manipulabilities_are_the_single_queries(request, robot_name):
    """``frame_positions`` reads the placements alone (no Jacobian is computed) and equals
    ``frame_position``; ``manipulabilities`` (the batch) equals ``manipulability`` to
    round-off, and falls back to it for more than three rows."""
    robot = request.getfixturevalue(robot_name)
    rng = np.random.default_rng(8)
    tips = robot.fingertips
    for _ in range(3):
        robot.update(rng.uniform(np.maximum(robot.lower_limits, -1.0),
                                 np.minimum(robot.upper_limits, 1.0)))  # fmt: skip
        positions = robot.frame_positions(tips)
        assert not robot._frames  # no frame computed
        for name, row in zip(tips, positions):
            np.testing.assert_array_equal(row, robot.frame_position(name))
        np.testing.assert_array_equal(robot.frame_positions(tips), positions)  # cached frames
        for rows in ((0, 1, 2), (0, 1), (0, 1, 2, 5)):
            batch = robot.manipulabilities(tips, rows)
            single = [robot.manipulability(t, rows) for t in tips]
            np.testing.assert_allclose(batch, single, rtol=1e-12, atol=1e-18)
            if rows == (0, 1):  # every chain moves in x, y (the planar robot: not in z)
                assert min(single) > 0.0
    assert robot.manipulabilities([]) == [] and robot.frame_positions([]).shape == (0, 3)
