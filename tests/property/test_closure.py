"""Closure maps at random (wbqp/model/contact.py, wbqp/model/grasp.py; eqs. 4-11).

One contact, on random surfaces, contact variables, fingertip and object poses, pad
compressions and Euler bases: ``eta`` from the geometry closes the extended finger onto the
object pose; ``J_eta``, ``J_dl`` and ``G_i^T`` match central differences; re-basing the
Euler angles and moving to another chart of the rounded box's atlas keep the contact frame
and every pose. A grasp, on the planar robot and on Alex (sphere, spheroid, cylinder,
rounded box), at random configurations and object poses: the state built from the geometry
has zero closure error, ``J~`` matches central differences and :meth:`Grasp.rebased` keeps
every chain. The states and grasps are built with the helpers of tests/model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from tests.model.conftest import alex as alex  # the model tests' fixture: Alex, loaded once
from tests.model.test_contact import fingertip_from, pose_derivative, theta_columns_predicted
from tests.model.test_grasp import geometric_state
from tests.model.test_grasp import make_state as planar_state
from tests.model.test_grasp_3d import (
    SURFACE_CASES,
    TIPS,
    chain_poses,
    extended_jacobian_error,
    setup,
)
from wbqp.errors import InvalidInput
from wbqp.model.case_study import CASE_TIPS, case_grasp, case_start_configuration
from wbqp.model.contact import Contact, ContactType
from wbqp.model.rotations import euler_xyz, exp3, log3, rot_z
from wbqp.model.surfaces import RoundedBox, Sphere

from .strategies import SURFACES, chart_points, positions, rotations, surfaces

# theta away from det H = cos(theta2) = 0 (where a difference quotient of the angles is poor)
ANGLES = st.tuples(
    st.floats(-math.pi, math.pi), st.floats(-1.4, 1.4), st.floats(-math.pi, math.pi)
).map(np.array)
COMPRESSIONS = st.floats(0.0, 2e-3)
BASES = st.none() | rotations


def pose_error(a, b):
    """Largest position and rotation differences of two poses ``(R, p)``."""
    return max(float(np.abs(a[1] - b[1]).max()), float(np.linalg.norm(log3(a[0] @ b[0].T))))


@st.composite
def contacts(draw, margin=0.0, smooth=0.0):
    """A sliding contact on a random surface, its ``eta``, a fingertip pose and ``dl``."""
    surface = draw(surfaces)
    xi = surface.wrap(draw(chart_points(surface, margin, smooth)))
    if isinstance(surface, Sphere):
        assume(abs(math.cos(xi[1])) > 0.1)  # the chart's poles
    contact = Contact("tip", surface, rest_length=draw(st.floats(0.003, 0.02)))
    base = draw(BASES)
    if base is not None:
        contact = contact.with_theta_base(base)
    eta = np.concatenate([xi, draw(ANGLES)])
    return contact, eta, draw(rotations), draw(positions), draw(COMPRESSIONS)


# -- one contact ------------------------------------------------------------------------------


@given(contacts(), rotations, positions)
def test_eta_from_the_geometry_closes_the_extended_finger(case, R_o, o_o):
    """The fingertip placed by eta against an object pose: initialize() finds eta back (the
    foot of the perpendicular; the same R_cf) and the closure map gives the object pose."""
    contact, eta, _, _, dl = case
    plain = contact.with_theta_base(None)
    R_F, o_F = fingertip_from(plain, R_o, o_o, eta, dl)  # R_cf = R(theta), no base
    for chain in (plain, plain.rebased(eta)[0]):  # the same R_cf measured from another base
        found = chain.initialize(R_F, o_F, R_o, o_o)
        assert pose_error(chain.object_pose(R_F, o_F, found, dl), (R_o, o_o)) < 1e-10
        point = chain.surface.point(found[:2])
        np.testing.assert_allclose(point, contact.surface.point(eta[:2]), atol=1e-10)
        R_cf = chain.base_rotation @ euler_xyz(found[2:])
        np.testing.assert_allclose(R_cf, euler_xyz(eta[2:]), atol=1e-9)


@given(contacts(margin=1e-4, smooth=1e-4), st.lists(st.floats(-1, 1), min_size=6, max_size=6))
def test_contact_jacobians_match_central_differences(case, twist):
    """Eq. 9: ``G_i^T v_o = J_eta etadot + J_dl dldot`` (fingertip still) and
    ``G_i^T v_o = v_F`` (contact variables still)."""
    contact, eta, R_F, o_F, dl = case
    ck = contact.kinematics(R_F, o_F, eta, dl)
    for j in range(5):

        def moved(s, j=j):
            shifted = eta.copy()
            shifted[j] += s
            return contact.object_pose(R_F, o_F, shifted, dl)

        predicted = np.linalg.solve(ck.grasp_transpose, ck.eta_jacobian[:, j])
        np.testing.assert_allclose(
            pose_derivative(moved), predicted, atol=1e-7 * max(1, np.abs(predicted).max())
        )
    along_dl = pose_derivative(lambda s: contact.object_pose(R_F, o_F, eta, dl + s))
    np.testing.assert_allclose(ck.grasp_transpose @ along_dl, ck.compression_jacobian, atol=1e-8)
    w = np.array(twist)

    def tip_moved(s):
        return contact.object_pose(exp3(w[3:] * s) @ R_F, o_F + w[:3] * s, eta, dl)

    np.testing.assert_allclose(ck.grasp_transpose @ pose_derivative(tip_moved), w, atol=1e-7)


@given(contacts(), st.floats(-math.pi, math.pi))
def test_rebasing_keeps_the_contact_frame_and_the_closure_map(case, theta2):
    """``R_base' R(0) = R_base R(theta)`` at any angles (here also at the singularity)."""
    contact, eta, R_F, o_F, dl = case
    eta = eta.copy()
    eta[3] = theta2
    new, eta_new = contact.rebased(eta)
    np.testing.assert_array_equal(eta_new, [*eta[:2], 0.0, 0.0, 0.0])
    assert not new.needs_rebase(eta_new)
    np.testing.assert_allclose(
        new.base_rotation, contact.base_rotation @ euler_xyz(eta[2:]), atol=1e-15
    )
    before, after = contact.kinematics(R_F, o_F, eta, dl), new.kinematics(R_F, o_F, eta_new, dl)
    for name in ("rotation_object", "position_object", "contact_point", "contact_normal"):
        np.testing.assert_allclose(getattr(after, name), getattr(before, name), atol=1e-14)
    np.testing.assert_allclose(after.grasp_transpose, before.grasp_transpose, atol=1e-14)
    np.testing.assert_allclose(after.compression_jacobian, before.compression_jacobian, atol=1e-14)
    np.testing.assert_allclose(after.eta_jacobian[:, :2], before.eta_jacobian[:, :2], atol=1e-13)
    if abs(math.cos(theta2)) > 1e-3:  # J_theta' = J_theta (R_b H)^-1 R_b' H' (H invertible)
        T = theta_columns_predicted(contact, eta, new, eta_new, R_F)
        np.testing.assert_allclose(
            after.eta_jacobian[:, 2:], before.eta_jacobian[:, 2:] @ T, atol=1e-9
        )
    planar = Contact("tip", contact.surface, ContactType.PLANAR_SLIDING)
    with pytest.raises(InvalidInput, match="never re-based"):
        planar.rebased(eta)


@given(SURFACES["rounded_box"], st.data())
def test_a_chart_switch_keeps_the_contact_point_and_frame(box, data):
    """A contact moved to any chart of the atlas that reaches its point (Contact.recharted)."""
    xi = box.wrap(data.draw(chart_points(box)))
    contact = Contact("tip", box, theta_base=data.draw(BASES))
    eta = np.concatenate([xi, data.draw(ANGLES)])
    R_F, o_F, dl = data.draw(rotations), data.draw(positions), data.draw(COMPRESSIONS)
    point = box.point(xi)
    charts = [c for c in box.atlas() if abs(c.latitude(point)) <= c.latitude_limit]
    chart = data.draw(st.sampled_from(charts))
    new, eta_new = contact.recharted(eta, chart)
    assert new.surface is chart and isinstance(chart, RoundedBox)
    np.testing.assert_array_equal(eta_new[2:], 0.0)
    before, after = contact.kinematics(R_F, o_F, eta, dl), new.kinematics(R_F, o_F, eta_new, dl)
    for name in ("rotation_object", "position_object", "contact_point", "contact_normal"):
        np.testing.assert_allclose(getattr(after, name), getattr(before, name), atol=1e-12)
    np.testing.assert_allclose(after.grasp_transpose, before.grasp_transpose, atol=1e-12)


# -- a grasp on the planar robot -------------------------------------------------------------------


@st.composite
def planar_cases(draw):
    """A partition of the four tips (holding, sliding, inactive), a configuration near the
    case study's start and an object pose near the origin."""
    roles = draw(st.lists(st.sampled_from("hsi"), min_size=4, max_size=4))
    holding = tuple(t for t, r in zip(CASE_TIPS, roles) if r == "h")
    sliding = tuple(t for t, r in zip(CASE_TIPS, roles) if r == "s")
    q = case_start_configuration() + np.array(
        draw(st.lists(st.floats(-0.03, 0.03), min_size=14, max_size=14))
    )
    R_o = rot_z(draw(st.floats(-0.1, 0.1)))
    p_o = np.array([draw(st.floats(-0.005, 0.005)), draw(st.floats(-0.005, 0.005)), 0.0])
    return holding, sliding, q, R_o, p_o


@given(planar_cases())
def test_planar_state_from_the_geometry_has_no_closure_error(planar_robot, case):
    holding, sliding, q, R_o, p_o = case
    grasp = case_grasp(planar_robot, holding=holding, sliding=sliding)
    state = geometric_state(grasp, q, R_o, p_o)
    assert np.abs(grasp.object_pose_errors(state)).max(initial=0.0) < 1e-10
    # with every pad at one compression the chains miss only along their contact normals
    fixed = planar_state(grasp, q, R_o, p_o, dl=1e-4)
    errors = grasp.object_pose_errors(fixed).reshape(-1, 6)
    for error, ck in zip(errors, grasp.evaluate(fixed).contacts):
        assert np.abs(error[3:]).max() < 1e-10
        assert np.linalg.norm(np.cross(error[:3], ck.contact_normal)) < 1e-10


# -- a grasp on Alex ------------------------------------------------------------------------------


@st.composite
def alex_moves(draw):
    """A surface case, a joint offset (rad) and an object displacement (rotation, m)."""
    name = draw(st.sampled_from(SURFACE_CASES))
    dq = np.array(draw(st.lists(st.floats(-0.02, 0.02), min_size=29, max_size=29)))
    w = np.array(draw(st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3)))
    dp = np.array(draw(st.lists(st.floats(-0.004, 0.004), min_size=3, max_size=3)))
    return name, dq, w, dp


@settings(max_examples=20)
@given(alex_moves())
def test_alex_state_from_the_geometry_has_no_closure_error(alex, move):
    name, dq, w, dp = move
    grasp, state0 = setup(alex, name)
    q = alex.integrate(state0.q, dq)
    R_o, p_o = exp3(w) @ state0.object_rotation, state0.object_position + dp
    state = geometric_state(grasp, q, R_o, p_o)
    assert np.abs(grasp.object_pose_errors(state)).max() < 1e-10


@settings(max_examples=12)  # each example: 59 columns x 2 evaluations of the six chains
@given(st.sampled_from(SURFACE_CASES), st.data())
def test_alex_extended_jacobian_matches_central_differences(alex, name, data):
    grasp, state0 = setup(alex, name)
    offset = data.draw(st.lists(st.floats(-0.02, 0.02), min_size=grasp.n, max_size=grasp.n))
    state = grasp.unpack(state0, grasp.pack(state0) + np.array(offset))
    assert extended_jacobian_error(grasp, state) < 1e-7


@settings(max_examples=20)
@given(st.sampled_from(SURFACE_CASES), st.data())
def test_alex_rebasing_keeps_every_chain(alex, name, data):
    """Random angles, some past the threshold |cos(theta2)| < 0.5, some not."""
    grasp, state0 = setup(alex, name)
    eta = state0.eta.copy()
    for i in range(len(TIPS)):
        eta[i, 2:] = data.draw(ANGLES)
        eta[i, 3] = data.draw(st.floats(-math.pi, math.pi))
    state = state0.replace(eta=eta)
    new_grasp, new_state = grasp.rebased(state)
    due = [abs(math.cos(t)) < 0.5 for t in eta[:, 3]]
    assert (new_grasp is grasp) == (not any(due))
    for i, (contact, was_due) in enumerate(zip(new_grasp.contacts, due)):
        if was_due:
            np.testing.assert_array_equal(new_state.eta[i, 2:], 0.0)
        else:
            assert contact is grasp.contacts[i]
            np.testing.assert_array_equal(new_state.eta[i], eta[i])
    np.testing.assert_array_equal(new_state.eta[:, :2], eta[:, :2])
    for a, b in zip(chain_poses(grasp, state), chain_poses(new_grasp, new_state)):
        assert pose_error(a, b) < 1e-14
    old, new = grasp.evaluate(state), new_grasp.evaluate(new_state)
    for a, b in zip(old.contacts, new.contacts):
        np.testing.assert_allclose(b.contact_point, a.contact_point, atol=1e-15)
        np.testing.assert_allclose(b.contact_normal, a.contact_normal, atol=1e-15)
    np.testing.assert_allclose(new.grasp_transpose, old.grasp_transpose, atol=1e-15)
